"""The learning laws (SPEC §6), one update per trial: the proposed law (paper
eq. 6) and its gain design, the conventional model-inverse law, the
practitioners' P-type with lead, and norm-optimal ILC along the observer.
Each law is a Python class that validates and owns the buffers, over a
compiled kernel (`_ilc`, `_norm_optimal`) and a NumPy oracle."""
