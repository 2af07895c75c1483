"""The physics of the middle finger: parameters, geometry, muscles, extensor mechanism, activation."""
