"""Registries of named classes: built-ins plus entry-point plugins (blocks, drivers)."""

from __future__ import annotations

#: the module prefix of auvrig's own plugins (registered through entry points like any)
OWN_PREFIX = "auvrig."


def load_registry(eps, base: type, builtins, broken: dict[str, str]) -> dict[str, type]:
    """``{type_name: class}`` for the built-ins, then the plugins among entry points ``eps``.

    A plugin may not shadow a built-in. One that fails to load, or is not a
    subclass of ``base`` whose ``type_name`` equals its entry-point name, is
    left out and its reason recorded in ``broken`` (so one broken package
    does not take the rest down, and an error can name it).
    """
    reg = {cls.type_name: cls for cls in builtins}
    eps = list(eps)
    # Our own entry points first (a registry with no built-ins lists its own there too):
    # a third-party one of the same name is refused, not allowed to shadow it.
    eps.sort(key=lambda ep: not ep.value.startswith(OWN_PREFIX))
    for ep in eps:
        if ep.name in reg:
            if not ep.value.startswith(OWN_PREFIX):
                broken.setdefault(f"{ep.name} ({ep.value})",
                                  f"{ep.value} would shadow auvrig's own '{ep.name}'")
            continue
        try:
            cls = ep.load()
        except Exception as exc:
            broken[ep.name] = f"{ep.value} failed to load: {exc}"
            continue
        if not (isinstance(cls, type) and issubclass(cls, base)) or cls.type_name != ep.name:
            broken[ep.name] = f"{ep.value} is not a {base.__name__} with type_name '{ep.name}'"
            continue
        reg[ep.name] = cls
    return reg
