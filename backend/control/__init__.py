"""Discrete-time controllers: pure numerical code, one sample in, motor current out."""
