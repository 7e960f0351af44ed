"""Toy stages for the engine tests: numbers in text files, no motion."""
