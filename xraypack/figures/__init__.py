"""Matplotlib figures of profiles, fits and segmentation checks."""
