"""Offline simulation: plant + controller + reference -> time series and metrics (pure)."""
