"""The closed loop: decoded ball state -> strike policy -> flippers, on any compiled ``Program``.

``loop`` (PinballSim -> display -> camera -> AECP -> ``Program.step`` ->
``decoder`` -> ``policy`` -> flippers), ``decoder`` (spikes -> game-frame
``BallState``), ``policy`` (constant-velocity prediction, strike regions).
It takes a compiled program and never compiles one. May import:
``snn_graph``, ``events``, ``pinball_model``, ``sim``.
"""
