"""Online pose recovery (§3.3–3.8): the single-frame cascade and temporal integration."""
