"""The compiled side of training: the loop's carry, an agent's steps (act, record, update) and the
fused evaluation's, the trainer that scans them in chunks, the guard against non-finite values,
how variants share one program (study) and how programs lie on several devices (sharding)."""
