"""Simulation: fixed-step RK4 closed loops, single trajectory and batched (Monte Carlo)."""
