"""Offline training of the probability models (§3.4.3, §3.5, §3.7) from labelled sequences and motion data.

The models themselves, and their section of the library file, are in :mod:`mvpose.models`.
"""
