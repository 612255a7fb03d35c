"""Embedding a QR code into a B-spline surface (the paper, sections 3-5)."""
