"""Rigid-body mechanics of the Stewart platform (seed 001 Eq. 1-5, Appendix A and D)."""
