"""paintscan processing package."""
