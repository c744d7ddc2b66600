"""Scoring of detection, tracking, prediction and navigation against truth (arrays in, dataclass results out)."""
