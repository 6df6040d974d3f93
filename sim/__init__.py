"""The simulated world: physics, tables, PinballSim (interactive) and the minimal sim,
display, renderer, event camera, the sim -> display -> camera pipeline, and human play.

May import: ``snn_graph``, ``events`` (the camera writes event arrays). Nothing here
knows about networks, backends or the policy.
"""
