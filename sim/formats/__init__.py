"""Decoders of event-camera file formats used by ``sim.event_files``."""
