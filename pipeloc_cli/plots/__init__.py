"""Figures: one log (the paper's Fig. 3) and a sweep (Fig. 4), drawn from data the flows read."""
