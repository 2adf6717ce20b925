"""Transcriptions of a transition problem into a nonlinear program (one module per method)."""
