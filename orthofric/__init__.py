"""orthofric: TFETI + KPRGP for 3D contact with orthotropic Coulomb friction."""

__version__ = "0.1.0"
