"""Differentiable classical synthesis: pole placement, Riccati-based LQR, observers."""

from .place import acker, place, poly_from_roots

__all__ = ["acker", "place", "poly_from_roots"]
