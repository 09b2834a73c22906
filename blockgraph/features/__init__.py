"""Automatic tie points for frame cameras (OpenCV): SIFT, matching, tracks, initialisation."""
