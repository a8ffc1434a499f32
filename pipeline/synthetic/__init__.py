"""Synthetic stereo power-line scenes with exact ground truth (issue: synthetic scenes)."""
