"""The methods of Experiment 2, one module each, registered by name (SPEC 1, 6, 7).

    from immorl_jax import methods
    methods.names()          # every registered method's name, in table order
    methods.get(name)        # the method object registered under that name
    methods.register(m)      # add a method: an instance of a methods.base.Method subclass

Every layer above the learners (the config's checks, the CLI's choices, ``jobs.run``,
Experiments 1 and 2, the report's tables and figures) iterates this registry, so a new method
is one module plus one ``register`` call. Outside packages add theirs through the entry-point
group ``immorl_jax.methods`` (the ecosystem's plugin convention), e.g. in their
``pyproject.toml``::

    [project.entry-points."immorl_jax.methods"]
    my-method = "my_package.my_module:MY_METHOD"

where ``MY_METHOD`` is a ``Method`` instance (or a subclass, instantiated on loading). They are
loaded the first time the registry is read. See ``docs/architecture.md`` for a worked example.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Tuple

from immorl_jax import plugins, validation
from immorl_jax.shared_settings import SHARED_FIELDS
from immorl_jax.methods.base import BASELINE, CONTROL, OTHER, PEER, PROPOSED, REFERENCE, ROLES, Method, Trained

ENTRY_POINT_GROUP = "immorl_jax.methods"
DEFAULT = "im-morl"  # the method a run uses when none is named: the paper's own

_REGISTRY: Dict[str, Method] = {}
_loaded = False


def register(method: Method, *, replace: bool = False) -> Method:
    """Adds ``method`` (a ``Method`` instance) to the registry under ``method.name`` (SPEC 1; STYLE 9).

    Raises:
        ValueError: not a ``Method``, a name already taken (unless ``replace``), a missing
            label, an unknown role, or a field its ``Static`` or ``Numbers`` reads that its
            ``Settings`` does not declare.
    """
    _ensure_loaded()
    if isinstance(method, type) and issubclass(method, Method):
        try:
            method = method()
        except TypeError as err:  # an abstract method left out: train or start
            raise ValueError(f"method class {method.__name__} cannot be registered: {err}") from None
    if not isinstance(method, Method):
        raise ValueError(f"method must be an instance of immorl_jax.methods.base.Method, got {type(method).__name__}")
    if not isinstance(method.name, str) or not method.name or method.name != method.name.strip():
        raise ValueError(f"method.name must be a non-empty name without spaces around it, got {method.name!r}")
    if method.name in _REGISTRY and not replace and _REGISTRY[method.name] is not method:
        raise ValueError(f"method name {method.name!r} is already registered; pass replace=True to replace it")
    if not method.label:
        raise ValueError(f"method {method.name!r} needs a label (how tables print it)")
    validation.check_choice(f"method {method.name!r} role", method.role, ROLES)
    if not dataclasses.is_dataclass(method.Settings):
        raise ValueError(f"method {method.name!r}: Settings must be a dataclass of its own settings "
                         f"(immorl_jax.settings.setting fields), got {method.Settings!r}")
    declared = {f.name for f in dataclasses.fields(method.Settings)}
    shared = sorted(declared & set(SHARED_FIELDS))
    if shared:
        raise ValueError(f"method {method.name!r} declares shared config fields {shared} in its Settings; "
                         "they reach it through run / numbers already (a method's settings are its own)")
    bare = [f.name for f in dataclasses.fields(method.Settings)
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING or "help" not in f.metadata]
    if bare:
        raise ValueError(f"method {method.name!r}: declare its settings {bare} with immorl_jax.settings.setting(default, "
                         "help, ...): every setting needs a default and a help line (the config and the CLI read them)")
    missing = [f for f in method.fields() if f not in declared]
    if missing:
        raise ValueError(
            f"method {method.name!r} reads fields {missing} in its Static or Numbers that its Settings "
            f"does not declare; declare each in {method.Settings.__name__} with its default and help"
        )
    _REGISTRY[method.name] = method
    return method


def unregister(name: str) -> None:
    """Removes a method (a test's throwaway method, say)."""
    _ensure_loaded()
    validation.check_choice("method", name, tuple(_REGISTRY))
    del _REGISTRY[name]


def _ensure_loaded() -> None:
    """Registers the built-in methods, then the entry points' (once, on the first use)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    from immorl_jax.methods import gpi_ls, immorl, mpmoql, null, ols, tlo

    for builtin in (ols.OLS(), tlo.TLO(), immorl.IMMORL(), immorl.RMMORL(), null.Null(), mpmoql.MPMOQL(),
                    gpi_ls.GPILS()):
        register(builtin)
    load_entry_points()


def load_entry_points() -> Tuple[str, ...]:
    """Registers the methods of the ``immorl_jax.methods`` entry-point group (done on the first
    read of the registry; call it again after installing a plugin in a running session).

    A plugin that fails to load, or whose name is taken, is skipped with a ``RuntimeWarning``
    naming it: a broken outside package must not break the library. Returns the names added.
    """
    _ensure_loaded()
    return plugins.load(ENTRY_POINT_GROUP, "method", lambda ep, obj: register(obj).name)


def get(name: str) -> Method:
    """The registered method called ``name`` (an unknown name gets the allowed ones, and the
    closest, in a ``ValueError``): the one way from a name to a method (STYLE 9)."""
    _ensure_loaded()
    validation.check_choice("method", name, names())
    return _REGISTRY[name]


def names() -> Tuple[str, ...]:
    """Every registered method's name, in table and figure order."""
    _ensure_loaded()
    return tuple(sorted(_REGISTRY, key=lambda n: (_REGISTRY[n].order, n)))


def all_methods() -> Tuple[Method, ...]:
    """Every registered method, in table and figure order."""
    return tuple(_REGISTRY[n] for n in names())


def with_role(role: str) -> Tuple[Method, ...]:
    """The registered methods of one role (``methods.base.ROLES``), in order."""
    validation.check_choice("role", role, ROLES)
    return tuple(m for m in all_methods() if m.role == role)


def predicting() -> Tuple[str, ...]:
    """The methods that record a reward predictor's error (Table 4; Figure 10), in order."""
    return tuple(m.name for m in all_methods() if m.predicts_rewards)


def paper_methods(metric: Optional[str] = None) -> Tuple[str, ...]:
    """The methods the paper reports numbers for (SPEC 8), in order; with ``metric``
    (``"prediction_error"``, ``"sum_of_medians"``, ``"hypervolume"``) those it reports that
    metric for (Table 4: IM-MORL and RM-MORL; Tables 5-8: OLS, TLO and IM-MORL)."""
    return tuple(m.name for m in all_methods() if (metric in m.paper if metric else m.paper))


def reference() -> Optional[str]:
    """The reference method the scores are measured from (the first of role ``REFERENCE``:
    null, no training; SPEC 7), or None when none is registered."""
    found = with_role(REFERENCE)
    return found[0].name if found else None


__all__ = ["BASELINE", "CONTROL", "DEFAULT", "ENTRY_POINT_GROUP", "Method", "OTHER", "PEER", "PROPOSED", "REFERENCE",
           "ROLES",
           "Trained", "all_methods", "get", "load_entry_points", "names",
           "paper_methods", "predicting", "reference", "register", "unregister", "with_role"]
