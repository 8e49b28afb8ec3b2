"""The target's arithmetic: fixed-point (Q-format, saturating) kernels of the
observer and the model-based laws, their tables, and a pure-integer Python
reference (`fixed_reference`) the golden vectors come from."""
