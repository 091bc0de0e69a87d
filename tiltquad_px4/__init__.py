"""tiltquad-px4: model, PX4 configuration, HIL/SITL bridge and log tools for tilt-rotors."""

__version__ = "0.1.0"
