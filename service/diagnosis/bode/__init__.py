"""Model against a measured 1X Bode: modal fit, the FE model's Bode in a Ritz basis, the diagnosis (docs/rk4.md)."""
