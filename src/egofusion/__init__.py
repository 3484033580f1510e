"""egofusion: multimodal egomotion estimation platform."""

__version__ = "0.1.0"
