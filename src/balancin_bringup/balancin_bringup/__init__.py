"""balancin_bringup: the launcher, recorder, player, report, demo and Allan CLI (the top layer)."""
