"""Physical constants shared by guidance, planner and sim: each is written once, here."""

#: Gravitational acceleration [m/s^2]; the paper's value, the default of every ``g_mps2`` (TOML [scenario] g_mps2).
G_MPS2 = 9.8
