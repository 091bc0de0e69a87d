"""PX4 file formats: legacy mixer files (read, check, evaluate) and the generators of mixers,
airframe scripts and parameter files."""
