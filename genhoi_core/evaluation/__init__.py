"""Evaluation runners: they turn models + held-out data into tables of metrics."""
