"""LiverResectionPlanning Slicer module (the full module replaces this placeholder)."""
