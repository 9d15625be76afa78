"""Vehicle models behind the :class:`~sim.models.base.VehicleModel` protocol.

``base`` holds the protocols, ``integrate`` the generic RK4 step, ``point_mass`` the paper's 3-DOF model and
``jsbsim/`` the 6-DOF fleet (imported lazily: it is the only package that imports ``jsbsim``).
"""
