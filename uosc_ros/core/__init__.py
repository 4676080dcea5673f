"""The per-tick controller core (:class:`~uosc_ros.core.controller.ControllerCore`), its
control laws, the torque guard and what it knows of fault reactions."""
