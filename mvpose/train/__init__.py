"""Offline training of the probability models (§3.4.3, §3.5, §3.7): the motion transition model of eq. 17."""
