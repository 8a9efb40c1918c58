"""selfprop: self-driven inelastic disks in LAMMPS.

Kept free of imports: ``selfprop.fix_selfprop`` is imported by ``lammps`` itself
(through the ``lammps.plugins`` entry point) while ``lammps`` is being imported.
"""

__version__ = "0.1.0"
