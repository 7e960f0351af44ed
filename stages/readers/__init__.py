"""Readers of raw dataset files: each returns canonical ``schemas.clip.ClipRecord``s."""
