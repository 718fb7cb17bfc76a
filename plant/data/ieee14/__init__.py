"""IEEE 14-bus system (ANDES): a case folder converted from ANDES's PSS/E files (README.md)."""
