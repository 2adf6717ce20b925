"""Reading and writing: the TOML configuration, design tables (NPZ/CSV/MAT), the generated C controller."""
