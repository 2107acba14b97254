"""The built-in robots' one-line descriptions: read by `cwi robots list` without building a spec
(no mjlab) and by the specs themselves."""

BUILTIN_DESCRIPTIONS: dict[str, str] = {
  "oli": "LimX Oli (HU_D04_01), 31 DoF, 1.65 m, 52.9 kg; the CWI paper's robot",
  "g1": "Unitree G1, 29 DoF (no neck: no head command), from mjlab's asset zoo",
}
