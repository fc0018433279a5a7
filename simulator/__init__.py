"""doublespot simulator: scenes, geometry, wave optics, detector, I/O, data sets and campaigns."""
__version__ = "0.1.0"
