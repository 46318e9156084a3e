"""Verdicts: what a training's status claims, for one member or an ensemble, in words and in counts.

A status is a claim about behaviour (:data:`~dhp_torch.training.trainer.STATUSES`): ``converged`` means the
critic
stopped changing *and* its controller passed the verification on the model. An ensemble's verdict counts
its members, ``converged 4/5 (seed 4: unstable on model)``, and never stands for member 0 alone. Where
the evaluation on the true plant is known, the text also says how many settle there, so that
"converged" is never printed alone for a controller whose closed loop does not settle.
"""

from __future__ import annotations

from collections import Counter

from dhp_torch.core.errors import ConfigError

WORKS = "converged"


def _words(status: str) -> str:
    return status.replace("_", " ")


def ensemble_verdict(members: list[dict]) -> dict:
    """The ensemble's training verdict from its members' records (``status``, ``seed``, ``verified``).

    Returns ``status`` (the members' common status, else ``mixed``), ``converged`` (how many),
    ``runs``, ``verified`` (how many end with a verified controller), ``counts`` per status and
    ``text``: ``converged 4/5 (seed 4: unstable on model)``.
    """
    statuses = [m.get("status", "running") for m in members]
    counts = Counter(statuses)
    n, ok = len(members), counts.get(WORKS, 0)
    others = [
        f"seed {m.get('seed', j)}: {_words(m.get('status', 'running'))}"
        for j, m in enumerate(members)
        if m.get("status") != WORKS
    ]
    if len(others) > 4:  # a long list of failures: counts instead
        others = [f"{c} {_words(s)}" for s, c in sorted(counts.items()) if s != WORKS]
    text = f"converged {ok}/{n}" + (f" ({', '.join(others)})" if others else "")
    return {
        "status": statuses[0] if len(counts) == 1 else "mixed",
        "converged": ok,
        "verified": sum(bool(m.get("verified")) for m in members),
        "runs": n,
        "counts": dict(counts),
        "text": text,
    }


def training_status(training: dict, evaluation: dict | None = None) -> str:
    """The training part of a summary line.

    One member: ``converged after 8 iterations``, ``stopped at i_max=40, not converged``,
    ``unstable on model after 32 iterations: <reason>``, ``diverged after 3 iterations: <reason>``;
    an ensemble: its :func:`ensemble_verdict` text. With ``evaluation`` (the metrics of the true plant's
    closed loop) a verdict of ``converged`` whose controller does not settle there says so. Adds
    ``(reused from cache)`` for a training restored from ``train_cache``.
    """
    members = training.get("members")
    if members:
        text = ensemble_verdict(members)["text"]
        if evaluation and evaluation.get("members"):
            settled = sum(bool(m.get("settled")) for m in evaluation["members"])
            text += f"; {settled}/{len(evaluation['members'])} settle on the plant"
        return text + (" (reused from cache)" if training.get("reused_from") else "")
    status = training.get("status")
    if status is None:  # a summary written before ``status`` existed
        status = "converged" if training.get("converged") else "stopped_at_i_max"
        status = "diverged" if training.get("diverged") else status
    n = training.get("iterations")  # iterations run: i = 0 … n − 1, as training.json and the log number them
    after = "" if n is None else f" after {n} iteration{'s' * (n != 1)}"
    reason = " ".join(str(training.get("reason") or "").split())  # one line
    if status in ("diverged", "unstable_on_model", "unverified"):
        text = f"{_words(status)}{after}" + (f": {reason}" if reason else "")
    elif status == "stopped_at_i_max":
        text = "stopped at i_max" + ("" if n is None else f"={n}, not converged")
        text += f" ({reason})" if reason else ""
    else:
        text = f"{_words(status)}{after}"
    if status == WORKS and evaluation is not None and not evaluation.get("settled", True):
        text = (
            f"critic converged{after} and verified on the model, but the closed loop does not settle "
            "on the plant"
        )
    return text + (" (reused from cache)" if training.get("reused_from") else "")


def unverified_members(training: dict, member: int | None = None) -> list[str]:
    """The members whose controller never passed the verification on the model, each as ``seed s: status``.

    A member counts when its record says ``verified: false`` under a verification that was on (a
    status ``unverified`` means the user switched it off: their choice, not a failure). Empty: every
    member's kept iterate is a verified one. ``member``: that member of an ensemble only.
    """
    members = training.get("members", [training])
    return [
        f"seed {m.get('seed', j)}: {_words(str(m.get('status', 'running')))}"
        for j, m in enumerate(members)
        if (member is None or j == member) and not m.get("verified") and m.get("status") != "unverified"
    ]


def require_verified(
    training: dict, what: str, unverified: bool = False, key: str = "unverified", member: int | None = None
) -> str | None:
    """Refuse to hand out a controller that no verification passed, unless ``unverified`` is asked for.

    A training that diverged, or stopped with no iterate whose controller passed the verification on
    the model, keeps its last iterate, which may not even stabilise the model. ``what`` (``predict``,
    ``export``) is refused with a :class:`~dhp_torch.core.errors.ConfigError` on ``key`` naming the members
    and the way out; with ``unverified`` the call goes on and the returned line says what it uses
    (``None``: nothing to say). ``member``: only that member of an ensemble is handed out.
    """
    bad = unverified_members(training, member)
    if not bad:
        return None
    which = "; ".join(bad)
    if not unverified:
        raise ConfigError(
            key,
            f"{what} refused: no iterate of this training passed the verification on the model ({which}); "
            f"its last iterate may not stabilise the plant. Set {key}=true to use it anyway",
        )
    return (
        f"warning: {what} uses the last iterate, which never passed the verification on the model ({which})"
    )
