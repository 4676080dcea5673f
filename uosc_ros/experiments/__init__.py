"""Offline reproduction of the paper's experiments (Fig. 2–7): ControllerCore + ArmEmulator.

``python -m uosc_ros.experiments all`` (or ``uosc-experiments all``) runs every scenario of
``config/scenarios/`` and writes CSV time series, figures and Markdown tables; see
``uosc_ros.experiments.runner`` for the loop and ``...metrics`` for what is measured.
"""
