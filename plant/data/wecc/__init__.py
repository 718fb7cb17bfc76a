"""WECC 179-bus, 29-machine system (ANDES): a case folder converted from ANDES's PSS/E files (README.md)."""
