"""Analytic baselines: the thesis control laws, theorem bounds and consensus estimators."""
