"""Decoders of event-camera file formats used by ``events.files``."""
