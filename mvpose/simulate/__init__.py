"""Synthetic multi-view sequences with exact ground truth (`mvpose simulate`)."""
