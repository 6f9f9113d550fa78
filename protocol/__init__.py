"""paintscan protocol package."""
