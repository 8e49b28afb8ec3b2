"""The discrete state observer (SPEC §5, paper eq. 4): gain design, the
compiled step/run kernel (`_observer`) and its NumPy oracle."""
