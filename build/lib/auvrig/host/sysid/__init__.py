"""System identification on the host: the paper's methods (damping tests, added mass)."""
