"""Finite-element solver for a rigid tip indenting an elastic solid with surface tension.

Everything in this subpackage is dimensionless: lengths in units of the tip radius r, stresses in
units of the reduced modulus E* = E/(1-nu^2), forces in units of E* r^2, surface tension as
tau = t/(r E*). The scene layer converts to and from SI.

Modules, one concept each:
- mesh: the geometrically graded axisymmetric triangle mesh;
- forms: the weak forms of axisymmetric linear elasticity (displacement and mixed u-p);
- condense: assembly, one sparse factorisation, and the surface compliance matrix;
- surface: the surface-tension energy on the top surface (linearised and exact area);
- contact: the unilateral contact on the condensed surface problem (linearised tension:
  the exact piecewise-linear path in delta); exact_area: the exact-area Newton solver;
- adhesion: adhesive (JKR-type) frictionless contact with linearised tension, from the
  nested tied-node sets (both branches, parameterised by the contact radius);
  adhesion_exact: the same with the exact surface area (w on the cap area);
  cohesive: a Maugis-Dugdale cohesive zone (adhesion of finite range) on the same sets;
- solve: `SolverSettings` and `IndentationModel` (mesh, condensation, sweeps in delta), the
  public entry point (`get_model` caches one per settings).
"""
