"""Shell completion of the things the command line names: presets, shipped campaigns,
parameter and signal names (click's completion; README, "Shell completion").

Each completer is called by click while the shell asks (``_AUVRIG_COMPLETE``), never on
a normal run. Parameter and signal names come from the target the command would talk
to (asked with a short timeout, so a tab never hangs on an absent one), else from the
shipped presets: the names a user of them types.
"""

from __future__ import annotations

from click.shell_completion import CompletionItem

#: how long a tab waits for the target's names (s)
ASK_TARGET_S = 1.0


def _matching(names, incomplete: str) -> list[CompletionItem]:
    low = incomplete.lower()
    return [CompletionItem(n) for n in sorted(set(names)) if n.lower().startswith(low)]


def models(ctx, param, incomplete: str) -> list[CompletionItem]:
    """A preset's name, or a model file (the shell completes paths)."""
    from auvrig.shared.model.spec import preset_names

    return _matching(preset_names(), incomplete) + [CompletionItem(incomplete, type="file")]


def campaigns(ctx, param, incomplete: str) -> list[CompletionItem]:
    """A shipped campaign's name, or a campaign file."""
    from auvrig.host.campaign import shipped_campaigns

    return _matching(shipped_campaigns(), incomplete) + [CompletionItem(incomplete,
                                                                        type="file")]


def _preset_rows() -> tuple[set[str], set[str]]:
    """The parameter and signal names of every shipped preset."""
    from auvrig.shared.model.spec import load_model, preset_names

    params, signals = set(), set()
    for name in preset_names():
        spec = load_model(name)
        params |= {r["name"] for r in spec.param_table() if r.get("tunable")}
        signals |= set(spec.log_signals)
    return params, signals


def _from_target(ctx, what: str) -> set[str] | None:
    """``what`` ("params" or "signals") of the target the command names, or None."""
    root = ctx.find_root()
    opts = root.params if root is not None else {}
    try:
        from auvrig.host.client import Target

        if opts.get("zenoh_file"):  # credentials to read: not while the shell waits
            return None
        with Target(opts.get("target_name") or "auv1", opts.get("endpoint") or None,
                    timeout_s=ASK_TARGET_S) as t:
            rows = t.params() if what == "params" else t.signals()
        return {r["name"] for r in rows if what != "params" or r.get("tunable")}
    except Exception:  # noqa: BLE001 (no target, no answer, bad settings: fall back)
        return None


def params(ctx, param, incomplete: str) -> list[CompletionItem]:
    """A tunable parameter of the target's model (else of the presets)."""
    names = _from_target(ctx, "params")
    return _matching(names if names is not None else _preset_rows()[0], incomplete)


def signals(ctx, param, incomplete: str) -> list[CompletionItem]:
    """A signal of the target's model (else of the presets)."""
    names = _from_target(ctx, "signals")
    return _matching(names if names is not None else _preset_rows()[1], incomplete)
