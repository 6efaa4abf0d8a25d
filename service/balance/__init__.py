"""Two-plane balancing from 1X vectors: influence coefficients (nominal model, extended model,
empirical), GLS unbalance estimates with uncertainty, condition-level evaluation (docs/rk4.md)."""
