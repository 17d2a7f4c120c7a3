"""The zoo's builders: behaviour cloning of the 2019 human players, PPO self-play and MEP
populations, HSP biased partners, imported checkpoints and combat teams, and the build planner
(``zoo build``).  What they build is read at play time through :mod:`concordctl.teammates`."""
