"""Lowerings of snn_graph networks to simulators and hardware."""
