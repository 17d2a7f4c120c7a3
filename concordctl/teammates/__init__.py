"""Teammates at play time: the HDF5 zoo store, the policy architectures it holds, the scripted
partners, and batched play of a team of them on the engine.  The learners, the zoo's builders and
the evaluation all stand on this floor; it imports only the engine below it."""
