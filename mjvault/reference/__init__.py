"""Independent references for the vault model.

- `mjvault.reference.tmt`: the thesis' TMT equations of motion (Appendix B,
  eq. B.16) in plain numpy, integrated by classic RK4 with the elastica at
  every stage; also a thesis-style baseline (dt = 0.02 s, `scipy.optimize.fsolve`
  on the elliptic equations at every stage).
- `mjvault.reference.beamchain`: the pole as a chain of rigid links with hinge
  springs in MuJoCo, static (against the elastica) and dynamic (carrying the
  vaulter, with pole mass).

Neither is used by the simulator; both exist to check it.
"""
