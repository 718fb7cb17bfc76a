"""Kundur's two-area system (ANDES's modified version): a case folder converted from ANDES's PSS/E files (README.md)."""
