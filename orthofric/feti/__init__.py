"""TFETI: decomposition, tearing (B), the generalised inverse K⁺, the dual (F, d, G, e), PCG."""
