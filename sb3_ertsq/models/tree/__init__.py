"""The tree model of section 3.2: its array layout, compiled operations, invariants and Python wrapper."""
