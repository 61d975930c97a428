"""Perception: preprocessing, inference engines, output decoders, offline detectors."""
