"""Offline design and analysis: PD gain search, LQR design, sliding-mode check, loop margins."""
