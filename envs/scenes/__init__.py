"""Seeded procedural indoor floor plans made of boxes."""
