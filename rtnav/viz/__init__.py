"""Pictures: floor plans, paths, scans (matplotlib, headless)."""
