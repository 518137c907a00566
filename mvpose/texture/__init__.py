"""Texture model adaptation (§3.8): per-part texture maps, the eqs. 18-19 update and the eq. 20 likelihood."""
