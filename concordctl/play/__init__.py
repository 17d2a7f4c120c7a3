"""Overcooked in the browser: the ``play serve`` web app, its AI partners and the recorded games."""
