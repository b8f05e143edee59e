"""Evaluation: metrics (torch and numpy), the field's protocols, reports and validation figures."""
