"""Slicer adapters between MRML nodes and liverplan objects (no qt here)."""
