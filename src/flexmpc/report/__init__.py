"""Plots and the report (Markdown + HTML); takes results only, never simulates."""
