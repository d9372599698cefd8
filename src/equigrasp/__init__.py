"""equigrasp: learned grasp generation for dexterous hands and parallel-jaw grippers, on a CPU."""

__version__ = "0.1.0"
