"""Accuracy and calibration of trained models on their data."""
