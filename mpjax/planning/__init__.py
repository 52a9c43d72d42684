"""Planners: AICO (approximate inference control) and planning movement primitives (PMP)."""
