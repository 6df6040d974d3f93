"""Simulation layer: stimuli, PinballSim, camera, event packaging, policy."""
