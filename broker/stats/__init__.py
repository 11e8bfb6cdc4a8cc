"""Figures over the stored rides, for the operators' dashboard (`GET /api/v1/stats/...`)."""
