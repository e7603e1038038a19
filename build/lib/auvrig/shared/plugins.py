"""Registries of named classes: built-ins plus entry-point plugins (blocks, drivers)."""

from __future__ import annotations


def load_registry(eps, base: type, builtins, broken: dict[str, str]) -> dict[str, type]:
    """``{type_name: class}`` for the built-ins, then the plugins among entry points ``eps``.

    A plugin may not shadow a built-in. One that fails to load, or is not a
    subclass of ``base`` whose ``type_name`` equals its entry-point name, is
    left out and its reason recorded in ``broken`` (so one broken package
    does not take the rest down, and an error can name it).
    """
    reg = {cls.type_name: cls for cls in builtins}
    for ep in eps:
        if ep.name in reg:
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
