"""Peers the package is compared with: TSID (in its own environment) and a naive NumPy OSC.

``tsid_server`` runs under ``.venv-tsid`` and is never imported here; ``tsid_client`` and
``naive_osc`` run in the package's environment.
"""
