"""Friction on the TFETI dual: the law, the contact QP, the Coulomb fixed point, references."""
