"""Benchmarks (`make bench`): each module's run() returns named figures; see __main__."""
