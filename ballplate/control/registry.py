"""Find controllers by name: the built-ins, then the ``ballplate.controllers`` entry points.

A user's package adds a controller without touching ours by declaring, in its
``pyproject.toml``::

    [project.entry-points."ballplate.controllers"]
    my-ctrl = "my_package.module:MyController"

where ``MyController`` subclasses :class:`ballplate.control.base.Controller`.
"""

from __future__ import annotations

import importlib
import pkgutil

from ballplate.control.base import Controller
from ballplate.core.errors import ControllerError

ENTRY_POINT_GROUP = "ballplate.controllers"


def builtin_controllers() -> dict[str, type[Controller]]:
    from ballplate.control import controllers

    found: dict[str, type[Controller]] = {}
    for info in sorted(pkgutil.iter_modules(controllers.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{controllers.__name__}.{info.name}")
        for cls in getattr(module, "CONTROLLERS", ()):
            found[cls.name] = cls
    return found


def plugin_controllers() -> dict[str, type[Controller]]:
    from importlib import metadata  # read only when a name is not a built-in's (a slow scan)

    found: dict[str, type[Controller]] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:  # a broken third-party package must not break ours
            raise ControllerError(f"controller plugin '{ep.name}' ({ep.value}) failed to load: {exc}") from None
        if not (isinstance(cls, type) and issubclass(cls, Controller)):
            raise ControllerError(f"controller plugin '{ep.name}' ({ep.value}) is not a Controller subclass")
        found[ep.name] = cls
    return found


def all_controllers() -> dict[str, type[Controller]]:
    found = builtin_controllers()
    for name, cls in plugin_controllers().items():
        found.setdefault(name, cls)  # a plugin never silently replaces a built-in
    return found


def get_controller(name: str) -> type[Controller]:
    """The controller class named ``name``: a built-in, else a plugin (the entry points are read
    only when no built-in has the name: scanning every installed package is most of a start-up)."""
    builtin = builtin_controllers()
    if name in builtin:
        return builtin[name]
    found = all_controllers()
    if name not in found:
        raise ControllerError(f"unknown controller '{name}' (installed: {', '.join(sorted(found))})")
    return found[name]


def make_controller(name: str, rig, dt: float, params: dict | None = None) -> Controller:
    """Instantiate ``name`` with ``params`` over the rig config's ``[controller.params]``."""
    values = {}
    if rig.controller.name == name:
        values.update(rig.controller.params)
    values.update(params or {})
    return get_controller(name)(rig, dt, **values)


ESTIMATORS = ("kalman", "raw")


def make_estimator(rig, controller: Controller | None = None, params: dict | None = None,
                   kind: str | None = None, **overrides):
    """The estimator a controller asks for: the Kalman filter unless it wants raw measurements.

    Parameters
    ----------
    rig : RigConfig
        The rig the estimator models (camera noise and latency, ball inertia).
    controller : Controller, optional
        Whose ``estimator`` kind and ``estimator_options()`` to follow.
    params : dict, optional
        Estimator parameters (``--estimator-param``). Each value is taken from the first that sets
        it: these, the rig file's ``[estimator] params``, the controller's ``estimator_options()``
        (the values it was tuned with), the estimator's own defaults.
    kind : {"kalman", "raw"}, optional
        Overrides the controller's choice.
    **overrides
        Keyword settings of the Kalman filter: ``latency_s`` (0 for offline tracking) and
        ``dt``, the period its process noise is stated for (default: the control period).

    Returns
    -------
    Estimator
        A fresh estimator.
    """
    kind = kind or (controller.estimator if controller is not None else "kalman")
    if kind == "raw":
        from ballplate.control.passthrough import PassthroughEstimator

        return PassthroughEstimator()
    if kind != "kalman":
        raise ControllerError(f"unknown estimator '{kind}' (known: {', '.join(ESTIMATORS)})")
    from ballplate.control.estimator import KalmanEstimator

    options = dict(controller.estimator_options()) if controller is not None else {}
    options.update(rig.estimator.params)
    options.update(params or {})
    dt = overrides.pop("dt", rig.control_period)
    options.update(overrides)
    return KalmanEstimator(rig, dt, **options)
