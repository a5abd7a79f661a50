"""Evaluation: per-sample metrics and their aggregation."""
