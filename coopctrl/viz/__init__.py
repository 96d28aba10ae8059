"""Figures (matplotlib) and, later, meshcat views of the scenarios."""
