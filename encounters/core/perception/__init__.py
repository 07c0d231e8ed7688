"""Perception modes of the loop: ``truth``, ``surrogate`` and ``rendered`` (DESIGN.md section 6)."""
