"""sdjax: semantics-driven unsupervised monocular depth and ego-motion, in JAX.

A functional reimplementation of Wei, Feng and Zhou, *Semantics-Driven Unsupervised
Learning for Monocular Depth and Ego-Motion Estimation*.
"""

__version__ = "0.1.0"

from sdjax import _xla_cpu

# Before any computation starts JAX's CPU backend (SDJAX_YNN_REDUCE=0 only): see sdjax._xla_cpu.
_xla_cpu.apply()
