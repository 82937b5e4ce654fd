"""``rtk``: carrier-phase RTK/INS (the seed's future work V.D in full).

- ``ambiguity``: integer least-squares ambiguity resolution (LAMBDA / MLAMBDA), its validation
  and partial fixing.
"""
