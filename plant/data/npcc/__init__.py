"""NPCC 140-bus, 48-machine system (ANDES): a case folder converted from ANDES's PSS/E files (README.md)."""
