"""pkmlab's robots in other engines (issue 20): the MJCF export (``mjcf``), the spanning-tree URDF with
its loop closures (``urdf``) and the check of pkmlab's dynamics against MuJoCo's exact constrained solve
(``validate``). Design note: ``docs/mujoco.md``."""
