"""Collect registration features, train and calibrate the reliability model."""
