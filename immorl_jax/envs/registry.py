"""The env registry: ``make(name, **overrides) -> (env, params)``, the one way to build an
environment, and ``register`` / the ``immorl_jax.envs`` entry-point group, the way to add one.

    from immorl_jax import envs
    envs.names()                 # ('sar', 'dst', 'rg'): every registered env, in table order
    envs.make(name, **overrides) # (env, params)
    envs.spec(name)              # its EnvSpec: builder, aliases, order, Gymnasium id, env class
    envs.register(name, build)   # add one: build(**overrides) -> (env, params)

Every layer above the envs (the config's checks, the CLI's choices, ``jobs.run``, the
report's tables, the Gymnasium ids of ``immorl_jax.interop``) reads this registry, so a new env
is one module plus one ``register`` call. Outside packages add theirs through the entry-point
group ``immorl_jax.envs``, e.g. in their ``pyproject.toml``::

    [project.entry-points."immorl_jax.envs"]
    my-env = "my_package.my_module:SPEC"

where ``SPEC`` is an ``EnvSpec`` (name, builder, aliases, order, Gymnasium id) or a builder
function (registered under the entry point's name, with the defaults). They are loaded the
first time the registry is read. ``docs/architecture.md`` ("Adding an environment") has a worked
example.

Nothing here builds an env or starts JAX until ``make`` (or ``EnvSpec.env_type`` of an env
registered without its class) is called: reading the names is safe before
``immorl_jax.use_host_devices()``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

from immorl_jax import plugins, validation
from immorl_jax.envs.base import GridEnv

ENTRY_POINT_GROUP = "immorl_jax.envs"
DEFAULT = "dst"  # the env a run, the CLI and the Gymnasium adapters use when none is named
DEFAULT_ORDER = 100  # an env's place in tables when it names none: after the paper's three


def default_gym_id(name: str, aliases: Sequence[str] = ()) -> str:
    """The Gymnasium id an env gets when it names none: ``immorl/<first alias or name>-v0``."""
    return f"immorl/{aliases[0] if aliases else name}-v0"


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """One registered env: how to build it and how the library names and orders it (STYLE 9).

    Attributes:
        name: the canonical name (results files, tables, ``--env``); the ``name`` of the env
            the builder returns.
        builder: ``builder(**overrides) -> (env, params)``; it must work with no overrides (the
            canonical layout). Its keyword parameters are the overrides ``make`` accepts (a
            ``**kwargs`` builder takes any).
        aliases: other names ``make`` takes for it (e.g. ``"deep-sea-treasure"``).
        order: its place in tables and figures (lower first; ties by name).
        gym_id: its Gymnasium id (``immorl_jax.interop``); ``register`` fills in
            ``default_gym_id(name, aliases)`` when none is given.
        env_class: the ``GridEnv`` subclass the builder returns, if given: ``env_type`` then
            reads it without building the env.
    """

    name: str
    builder: Callable[..., Tuple[GridEnv, Any]]
    aliases: Tuple[str, ...] = ()
    order: int = DEFAULT_ORDER
    gym_id: Optional[str] = None
    env_class: Optional[type] = None

    @functools.cached_property
    def env_type(self) -> type:
        """The env's class (its properties: ``oracle_exact``, ``objective_names``, ...): the
        ``env_class`` given, else the class of the env the builder builds with no overrides
        (built once, then remembered)."""
        if self.env_class is not None:
            return self.env_class
        return type(make(self.name)[0])

    @property
    def oracle_exact(self) -> bool:
        """``GridEnv.oracle_exact`` of this env: whether the oracle's value is the optimum of a
        tabular learner, or only an upper bound of it (SPEC 7)."""
        return bool(self.env_type.oracle_exact)

    @property
    def time_objective(self):
        """``GridEnv.time_objective``: the objective that pays -1 a step, or None."""
        return self.env_type.time_objective

    @property
    def max_steps(self) -> int:
        """The episode cap of the env as ``make`` builds it with no overrides (SPEC 2)."""
        return int(self.env_type.max_steps)

    @property
    def oracle_bound_reason(self) -> str:
        """``GridEnv.oracle_bound_reason``: why the oracle is a bound (empty when exact; SPEC 7)."""
        return "" if self.oracle_exact else str(self.env_type.oracle_bound_reason)


_REGISTRY: Dict[str, EnvSpec] = {}
_ALIASES: Dict[str, str] = {}  # alias -> canonical name
_loaded = False


def _check_name(field: str, value) -> str:
    if not isinstance(value, str) or not value or value != value.strip():
        raise ValueError(f"{field} must be a non-empty name without spaces around it, got {value!r}")
    return value


def register(
    name: str,
    builder: Callable[..., Tuple[GridEnv, Any]],
    *,
    aliases: Sequence[str] = (),
    order: int = DEFAULT_ORDER,
    gym_id: Optional[str] = None,
    env_class: Optional[type] = None,
    replace: bool = False,
) -> EnvSpec:
    """Adds an env to the registry under ``name`` (see ``EnvSpec`` for the arguments; STYLE 9).

    Registering the same spec again is a no-op. The builder is not called here: ``make`` checks
    that what it returns is a ``GridEnv`` called ``name``.

    Returns:
        The ``EnvSpec`` registered (``gym_id`` filled in).

    Raises:
        ValueError: a bad name or alias, a builder that is not callable, a name, alias or
            Gymnasium id already taken (unless ``replace``, which first removes the env
            registered under ``name``), or an ``env_class`` that is not a ``GridEnv`` subclass
            called ``name``.
    """
    _ensure_loaded()
    _check_name("env name", name)
    if isinstance(builder, type) and issubclass(builder, GridEnv):
        raise ValueError(f"env {name!r}: builder must be a function returning (env, params), got the class "
                         f"{builder.__name__} (pass it as env_class=, with its builder)")
    if not callable(builder):
        raise ValueError(f"env {name!r}: builder must be callable, got {type(builder).__name__}")
    if isinstance(aliases, str):
        aliases = (aliases,)
    aliases = tuple(_check_name(f"env {name!r} alias", a) for a in aliases)
    if isinstance(order, bool) or not isinstance(order, int):
        raise ValueError(f"env {name!r}: order must be an integer, got {order!r}")
    if gym_id is None:
        gym_id = default_gym_id(name, aliases)
    _check_name(f"env {name!r} gym_id", gym_id)
    if env_class is not None:
        if not (isinstance(env_class, type) and issubclass(env_class, GridEnv)):
            raise ValueError(f"env {name!r}: env_class must be a GridEnv subclass, got {env_class!r}")
        if env_class.name != name:
            raise ValueError(f"env {name!r}: env_class {env_class.__name__}.name is {env_class.name!r}; "
                             "it must be the registered name")
    new = EnvSpec(name=name, builder=builder, aliases=aliases, order=order, gym_id=gym_id, env_class=env_class)
    if _REGISTRY.get(name) == new:
        return _REGISTRY[name]
    if name in _REGISTRY and not replace:
        raise ValueError(f"env name {name!r} is already registered; pass replace=True to replace it")
    others = {n: s for n, s in _REGISTRY.items() if n != name}
    taken = {n: n for n in others} | {a: s.name for s in others.values() for a in s.aliases}
    for word in (name,) + aliases:
        if word in taken:
            raise ValueError(f"env {name!r}: {word!r} already names the env {taken[word]!r}")
    if len(set((name,) + aliases)) != 1 + len(aliases):
        raise ValueError(f"env {name!r}: its name and aliases must be distinct, got {(name,) + aliases}")
    ids = {s.gym_id: s.name for s in others.values()}
    if gym_id in ids:
        raise ValueError(f"env {name!r}: the Gymnasium id {gym_id!r} is already the env {ids[gym_id]!r}'s")
    if name in _REGISTRY:
        _remove(name)
    _REGISTRY[name] = new
    _ALIASES.update({a: name for a in aliases})
    return new


def _remove(name: str) -> None:
    old = _REGISTRY.pop(name)
    for a in old.aliases:
        _ALIASES.pop(a, None)


def unregister(name: str) -> None:
    """Removes an env and its aliases (a test's throwaway env, say)."""
    _ensure_loaded()
    validation.check_choice("env name", name, names())
    _remove(name)


def _ensure_loaded() -> None:
    """Registers the built-in envs, then the entry points' (once, on the first use)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    from immorl_jax.envs import dst, rg, sar

    # The paper's order (its tables: SAR, DST, RG); SAR's Gymnasium id is given, not derived
    # from its alias, so the id a Gymnasium user names stays the same.
    register("sar", sar.build, aliases=("search-and-rescue",), order=10, gym_id="immorl/search-rescue-v0",
             env_class=sar.SearchAndRescue)
    register("dst", dst.build, aliases=("deep-sea-treasure",), order=20, env_class=dst.DeepSeaTreasure)
    register("rg", rg.build, aliases=("resource-gathering",), order=30, env_class=rg.ResourceGathering)
    load_entry_points()


def load_entry_points() -> Tuple[str, ...]:
    """Registers the envs of the ``immorl_jax.envs`` entry-point group (done on the first read
    of the registry; call it again after installing a plugin in a running session).

    An entry point loads an ``EnvSpec`` (registered as it says) or a builder function
    (registered under the entry point's name). One that fails to load, or whose name, alias or
    Gymnasium id is taken, is skipped with a ``RuntimeWarning`` naming it: a broken outside
    package must not break the library. Returns the names added.
    """
    _ensure_loaded()

    def add(ep, obj) -> str:
        if isinstance(obj, EnvSpec):
            fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
            return register(fields.pop("name"), fields.pop("builder"), **fields).name
        return register(ep.name, obj).name

    return plugins.load(ENTRY_POINT_GROUP, "env", add)


def names() -> Tuple[str, ...]:
    """Every registered env's canonical name, in table order (``EnvSpec.order``, then name)."""
    _ensure_loaded()
    return tuple(sorted(_REGISTRY, key=lambda n: (_REGISTRY[n].order, n)))


def aliases() -> Dict[str, str]:
    """Every alias, mapped to the canonical name it stands for."""
    _ensure_loaded()
    return dict(_ALIASES)


def canonical(name: str) -> str:
    """The canonical name of ``name`` (itself, or what an alias stands for); an unknown name
    gets a ``ValueError`` listing the allowed names and aliases, and the closest."""
    _ensure_loaded()
    if isinstance(name, str) and _ALIASES.get(name, name) in _REGISTRY:
        return _ALIASES.get(name, name)
    return validation.check_choice("env name", name, names() + tuple(_ALIASES))  # raises


def spec(name: str) -> EnvSpec:
    """The ``EnvSpec`` registered under ``name`` (or an alias of it)."""
    return _REGISTRY[canonical(name)]


def make(name: str, **overrides):
    """Builds an environment and its canonical params (SPEC 2; STYLE 5).

    Args:
        name: a registered env name (``immorl_jax.envs.names()``) or an alias of one
            (``immorl_jax.envs.aliases()``).
        **overrides: the builder's keyword arguments. The built-in envs all take ``max_steps``
            (default 100) and ``layout`` (``"canonical"`` or ``"random"``); DST also
            ``columns`` (10, or 11 for MO-Gymnasium's map) and ``values`` (``"concave"``,
            ``"convex"`` or 10 numbers); RG ``attack_ends_episode`` and ``attack_prob``; SAR
            ``death_min`` and ``death_max``.

    Returns:
        ``(env, params)``: the static env (hashable, safe as a ``jit`` static argument) and its
        params pytree (traced; ``vmap`` over stacked params to batch layouts).

    Raises:
        ValueError: an unknown name or override, an override out of range, or a builder that
            returned something other than a ``GridEnv`` called ``name``.
    """
    s = spec(name)
    parameters = inspect.signature(s.builder).parameters.values()
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        allowed = tuple(p.name for p in parameters)
        validation.check_known_keys(f"override for env {s.name!r}", overrides, allowed)
    built = s.builder(**overrides)
    env = built[0] if isinstance(built, tuple) and len(built) == 2 else None
    if not isinstance(env, GridEnv) or env.name != s.name:
        what = f"an env called {env.name!r}" if isinstance(env, GridEnv) else type(built).__name__
        raise ValueError(f"the builder of env {s.name!r} must return (env, params) with env a GridEnv whose "
                         f"name is {s.name!r}; it returned {what}")
    return built


def __getattr__(attr):
    # ENV_NAMES, the registry's names when read: an env registered later is in it.
    if attr == "ENV_NAMES":
        return names()
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
