"""paintscan edge package."""
