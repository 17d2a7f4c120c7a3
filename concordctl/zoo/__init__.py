"""The teammate zoo: the HDF5 store, policy architectures, batched play, and the builders
(behaviour cloning of the 2019 human players, PPO self-play and MEP populations)."""
