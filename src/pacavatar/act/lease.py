"""The control lease: one operator at a time drives the robot (robot side, pure, like ``safety.py``).

Zenoh's access control (``security.acl_config``) already limits who may publish commands to the
authorised operator identities; the lease chooses *one* of them, so a second operator started
later (another laptop, the clinician's, a forgotten one) cannot silently take over, and so a frame
with a forged sequence number or time stamp cannot lock out or fool the one driving.

The protocol (``msgs.ControlRequest`` on ``control``, the one typed shape of every control
request; times in the robot's clock, as the operator's commands; the wire form is its ``to_dict``)::

    operator -> robot  ControlRequest(T, "lease", operator="alice@pc1", claim=C, seq_base=B, takeover=False)
    operator -> robot  ControlRequest(T, "arm", claim=C)
    operator -> robot  ControlRequest(T, "release", claim=C)
    operator -> robot  SlamPrior(T, ..., claim=C)   on slam/prior: the saved map, only from the holder
    anyone   -> robot  ControlRequest(T, "disarm", reason="...")    (a stop is never refused)
    robot    -> all    robot/status["lease"] = {"holder": "alice@pc1", "tag": H, "number": N,
                        "expires_in_s": 1.8, "counters": {...}, "last_refusal": {...}}
                       and events lease.granted / lease.refused / lease.expired /
                       lease.taken_over / lease.released

* ``claim`` C is 128 random bits (32 hex digits) the operator makes once per run and sends only to
  the robot; its public ``tag`` H = the first 16 hex digits of SHA-256(C) tells an operator, in the
  robot's status, whether it is the holder. ``seq_base`` B is a random multiple of ``SEQ_WINDOW``
  (2**40) the operator also makes once per run: its commands' ``seq`` are B + 1, B + 2, ...
* A request is granted when no lease is live, or when the holder renews (same claim), or with
  ``"takeover": true`` (the clinician's button: the old holder is told, the robot is disarmed and
  the new holder must arm); otherwise it is refused and the refusal names the holder.
* A lease lasts ``lease_s`` (2 s) after the last grant, renewal or accepted command: each accepted
  command renews it, so a holder that stops sending loses it, and another operator may then ask.
* **The sequence space is per lease.** A command is the holder's when its ``seq`` lies in the
  holder's window [B, B + 2**40); within it ``seq`` must increase, by at most ``MAX_SEQ_JUMP``
  (2**16) from one accepted command to the next (they are less than ``lease_s`` apart). Anything
  else (another operator's window, a forged ``2**62``, even a forged jump inside the holder's own
  window) is refused *before* it can move the sequence on: the holder keeps control. Accepted
  commands leave with ``seq`` = N * 2**40 + (seq - B), so the safety layer's "newer than the last"
  rule holds across leases without being reset.
* **Time stamps** of commands and requests must be finite and within ``max_past_ms`` before /
  ``max_future_ms`` after the robot's clock (NaN, a stamp from the future, an old replay: refused).

Every refusal is counted by reason (``counters``), logged (at most once a second per reason, with
the running count) and kept as ``last_refusal`` for the status.
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
import secrets
from dataclasses import dataclass, replace
from typing import Any

from pacavatar.msgs import ControlRequest, Event, EventKind, SlamPrior, WheelCommand

__all__ = [
    "SEQ_WINDOW",
    "ControlLease",
    "Lease",
    "LeaseClaim",
    "LeaseConfig",
    "LeaseDecision",
    "claim_tag",
    "redact",
]

log = logging.getLogger(__name__)

SEQ_WINDOW = 1 << 40  # commands per lease window (348 years at 100 Hz)
MAX_WINDOWS = 1 << 22  # seq_base < 2**62, so every seq fits a signed 64-bit integer
MAX_SEQ_JUMP = 1 << 16  # within a lease, seq advances at most this much between accepted commands
_CLAIM_RE = re.compile(r"[0-9a-f]{32}")
MAX_NAME_CHARS = 64

REFUSALS = (
    "time_nan",
    "time_future",
    "time_past",
    "malformed",
    "no_lease",
    "not_holder",
    "out_of_sequence",
    "seq_jump",
    "held",
    "arm_not_holder",
    "release_not_holder",
    "prior_not_holder",
)


def claim_tag(claim: str) -> str:
    """The public tag of a secret claim (what the status shows)."""
    return hashlib.sha256(claim.encode()).hexdigest()[:16]


def redact(msg: Any) -> Any:
    """A control request as it may be recorded or shown: its secret claim replaced by the tag
    (a ``ControlRequest`` or its wire form; anything else unchanged)."""
    if isinstance(msg, (ControlRequest, SlamPrior)):
        return replace(msg, claim=f"tag:{claim_tag(msg.claim)}") if msg.claim else msg
    if isinstance(msg, dict) and isinstance(msg.get("claim"), str):
        return {**msg, "claim": f"tag:{claim_tag(msg['claim'])}"}
    return msg


@dataclass(frozen=True, slots=True)
class LeaseConfig:
    lease_s: float = 2.0  # a grant lasts this long after the last grant, renewal or accepted command
    max_past_ms: float = 200.0  # a stamp older than this is refused (the safety layer's command age)
    max_future_ms: float = 100.0  # a stamp ahead of the robot's clock by more than this is refused
    log_period_s: float = 1.0  # refusals of one reason are logged at most this often

    def __post_init__(self) -> None:
        if not 0.1 <= self.lease_s <= 60.0:
            raise ValueError(f"lease_s must be in 0.1..60, got {self.lease_s}")
        for name in ("max_past_ms", "max_future_ms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 10_000.0):
                raise ValueError(f"{name} must be in 0..10000 ms, got {v}")


@dataclass
class Lease:
    holder: str
    claim: str
    seq_base: int
    number: int
    granted_s: float
    expires_s: float
    last_seq: int = -1

    @property
    def tag(self) -> str:
        return claim_tag(self.claim)


@dataclass(frozen=True, slots=True)
class LeaseDecision:
    granted: bool
    reason: str  # "granted", "renewed", "taken_over" or a refusal reason
    holder: str | None  # who holds control after the decision
    revoked: Lease | None = None  # the lease a takeover ended (the runner disarms)


class ControlLease:
    """Pure: feed it control requests and commands with the robot's clock; it says which pass."""

    def __init__(self, config: LeaseConfig = LeaseConfig()) -> None:
        self.config = config
        self.lease: Lease | None = None
        self._number = 0
        self.counters: dict[str, int] = dict.fromkeys(REFUSALS, 0) | {
            "granted": 0,
            "taken_over": 0,
            "expired": 0,
            "released": 0,
            "accepted": 0,
        }
        self.last_refusal: dict[str, Any] | None = None
        self._events: list[Event] = []
        self._last_log: dict[str, float] = {}

    # -- the current holder ----------------------------------------------------------------------
    def current(self, now_s: float) -> Lease | None:
        """The live lease (an expired one ends here, with an event)."""
        lease = self.lease
        if lease is not None and now_s >= lease.expires_s:
            self.counters["expired"] += 1
            self._event(
                now_s,
                EventKind.LEASE_EXPIRED,
                f"{lease.holder} (lease {lease.number}) sent nothing for {self.config.lease_s:.1f} s",
            )
            self.lease = None
        return self.lease

    # -- checks ------------------------------------------------------------------------------------
    def _time_refusal(self, t_s: Any, now_s: float) -> str | None:
        if isinstance(t_s, bool) or not isinstance(t_s, (int, float)):
            return "malformed"
        t = float(t_s)
        if not math.isfinite(t):
            return "time_nan"
        if t > now_s + self.config.max_future_ms / 1000.0:
            return "time_future"
        if t < now_s - self.config.max_past_ms / 1000.0:
            return "time_past"
        return None

    def _refuse(self, reason: str, now_s: float, who: str, detail: str) -> None:
        self.counters[reason] += 1
        self.last_refusal = {"t_s": now_s, "reason": reason, "operator": who, "detail": detail}
        last = self._last_log.get(reason, -math.inf)
        if now_s - last >= self.config.log_period_s:
            self._last_log[reason] = now_s
            log.warning("lease: refused (%s, %d so far): %s", reason, self.counters[reason], detail)
            self._event(now_s, EventKind.LEASE_REFUSED, f"{reason}: {detail}")

    def _holder_text(self, now_s: float) -> str:
        lease = self.lease
        if lease is None:
            return "nobody holds control"
        return f"control is held by {lease.holder} for {max(0.0, lease.expires_s - now_s):.1f} s more"

    # -- control requests ----------------------------------------------------------------------------
    def on_request(self, req: ControlRequest, now_s: float) -> LeaseDecision:
        """A ``lease`` or ``release`` request."""
        who = req.operator[:MAX_NAME_CHARS] or "?"
        bad_time = self._time_refusal(req.t_s, now_s)
        lease = self.current(now_s)
        holder = lease.holder if lease is not None else None
        if bad_time is not None:
            self._refuse(bad_time, now_s, who, f"{req.request} request stamped {req.t_s!r} at robot time {now_s:.3f}")
            return LeaseDecision(False, bad_time, holder)
        claim = req.claim
        if req.request not in (ControlRequest.LEASE, ControlRequest.RELEASE) or not _CLAIM_RE.fullmatch(claim):
            self._refuse("malformed", now_s, who, "a lease/release request without a valid claim (32 hex digits)")
            return LeaseDecision(False, "malformed", holder)
        if req.request == ControlRequest.RELEASE:
            if lease is not None and secrets.compare_digest(lease.claim, claim):
                self.counters["released"] += 1
                self._event(now_s, EventKind.LEASE_RELEASED, f"{lease.holder} (lease {lease.number})")
                self.lease = None
                return LeaseDecision(True, "released", None)
            self._refuse("release_not_holder", now_s, who, f"release by a non-holder; {self._holder_text(now_s)}")
            return LeaseDecision(False, "release_not_holder", holder)
        seq_base = req.seq_base
        name = req.operator
        if (
            not 0 < len(name) <= MAX_NAME_CHARS
            or not name.isprintable()
            or seq_base % SEQ_WINDOW != 0
            or not 1 <= seq_base // SEQ_WINDOW < MAX_WINDOWS
        ):
            self._refuse(
                "malformed",
                now_s,
                who,
                "a lease request needs 'operator' (1..64 printable characters) and 'seq_base' (k * 2**40)",
            )
            return LeaseDecision(False, "malformed", holder)
        if lease is not None and secrets.compare_digest(lease.claim, claim):
            lease.expires_s = now_s + self.config.lease_s
            return LeaseDecision(True, "renewed", lease.holder)
        revoked = None
        if lease is not None:
            if not req.takeover:
                self._refuse("held", now_s, name, f"{name} asked for control; {self._holder_text(now_s)}")
                return LeaseDecision(False, "held", lease.holder)
            revoked = lease
        self._number += 1
        self.lease = Lease(
            holder=name,
            claim=claim,
            seq_base=seq_base,
            number=self._number,
            granted_s=now_s,
            expires_s=now_s + self.config.lease_s,
        )
        self.counters["granted"] += 1
        if revoked is not None:
            self.counters["taken_over"] += 1
            self._event(
                now_s, EventKind.LEASE_TAKEN_OVER, f"{name} took control from {revoked.holder} (lease {self._number})"
            )
            return LeaseDecision(True, "taken_over", name, revoked)
        self._event(now_s, EventKind.LEASE_GRANTED, f"{name} (lease {self._number})")
        return LeaseDecision(True, "granted", name)

    def admit_arm(self, req: ControlRequest, now_s: float) -> bool:
        """An arm request passes only from the holder, stamped in time."""
        return self._admit_holder("arm request", req.t_s, req.claim, now_s, "arm_not_holder")

    def admit_prior(self, prior: SlamPrior, now_s: float) -> bool:
        """A saved map to relocalise in (``slam/prior``) passes only from the holder, stamped in
        time: another operator's map would move the robot's frame under the one driving."""
        return self._admit_holder(f"saved map {prior.map_id[:16]!r}", prior.t_s, prior.claim, now_s, "prior_not_holder")

    def _admit_holder(self, what: str, t_s: Any, claim: Any, now_s: float, refusal: str) -> bool:
        bad_time = self._time_refusal(t_s, now_s)
        lease = self.current(now_s)
        if bad_time is not None:
            self._refuse(bad_time, now_s, "?", f"{what} stamped {t_s!r} at robot time {now_s:.3f}")
            return False
        if (
            lease is None
            or not isinstance(claim, str)
            or not _CLAIM_RE.fullmatch(claim)  # (compare_digest takes ASCII only)
            or not secrets.compare_digest(lease.claim, claim)
        ):
            self._refuse(refusal, now_s, "?", f"{what} from a non-holder; {self._holder_text(now_s)}")
            return False
        return True

    # -- commands ----------------------------------------------------------------------------------
    def admit_command(self, cmd: WheelCommand, now_s: float) -> WheelCommand | None:
        """The holder's fresh command, renumbered into the lease's place in one increasing sequence;
        None (counted) for anything else."""
        bad_time = self._time_refusal(cmd.t_s, now_s)
        lease = self.current(now_s)
        if bad_time is not None:
            self._refuse(bad_time, now_s, "?", f"command seq {cmd.seq} stamped {cmd.t_s!r} at robot time {now_s:.3f}")
            return None
        if isinstance(cmd.seq, bool) or not isinstance(cmd.seq, int):
            self._refuse("malformed", now_s, "?", "a command whose seq is not an integer")
            return None
        if lease is None:
            self._refuse("no_lease", now_s, "?", f"command seq {cmd.seq} while nobody holds control")
            return None
        offset = cmd.seq - lease.seq_base
        if not 0 <= offset < SEQ_WINDOW:
            self._refuse(
                "not_holder",
                now_s,
                "?",
                f"command seq {cmd.seq} is outside the holder's sequence space; {self._holder_text(now_s)}",
            )
            return None
        if offset <= lease.last_seq:
            self._refuse(
                "out_of_sequence", now_s, lease.holder, f"command seq offset {offset} not newer than {lease.last_seq}"
            )
            return None
        if lease.last_seq >= 0 and offset - lease.last_seq > MAX_SEQ_JUMP:
            # consecutive commands of one lease are < lease_s apart: a jump this far is forged
            self._refuse(
                "seq_jump",
                now_s,
                lease.holder,
                f"command seq jumps {offset - lease.last_seq} ahead of the last accepted",
            )
            return None
        lease.last_seq = offset
        lease.expires_s = now_s + self.config.lease_s
        self.counters["accepted"] += 1
        return replace(cmd, seq=lease.number * SEQ_WINDOW + offset)

    # -- output ------------------------------------------------------------------------------------
    def state(self, now_s: float) -> dict[str, Any]:
        """For ``robot/status``: who holds control (name and public tag), for how long, the counts."""
        lease = self.current(now_s)
        return {
            "holder": lease.holder if lease is not None else None,
            "tag": lease.tag if lease is not None else None,
            "number": lease.number if lease is not None else None,
            "expires_in_s": max(0.0, lease.expires_s - now_s) if lease is not None else None,
            "counters": dict(self.counters),
            "refused": sum(self.counters[k] for k in REFUSALS),
            "last_refusal": dict(self.last_refusal) if self.last_refusal is not None else None,
        }

    def events(self) -> list[Event]:
        ev, self._events = self._events, []
        return ev

    def _event(self, t_s: float, kind: str, detail: str) -> None:
        self._events.append(Event(t_s=t_s, kind=kind, detail=detail, source="lease"))


class LeaseClaim:
    """The operator's side: its name, secret claim and sequence base for one run, and the requests."""

    def __init__(self, name: str, claim: str | None = None, seq_base: int | None = None) -> None:
        if not 0 < len(name) <= MAX_NAME_CHARS or not name.isprintable():
            raise ValueError(f"operator name {name!r} must be 1..{MAX_NAME_CHARS} printable characters")
        self.name = name
        self.claim = claim or secrets.token_hex(16)
        self.seq_base = seq_base if seq_base is not None else (1 + secrets.randbelow(MAX_WINDOWS - 1)) * SEQ_WINDOW
        self.tag = claim_tag(self.claim)

    def request(self, t_s: float, takeover: bool = False) -> ControlRequest:
        return ControlRequest(
            t_s, ControlRequest.LEASE, operator=self.name, claim=self.claim, seq_base=self.seq_base, takeover=takeover
        )

    def arm(self, t_s: float) -> ControlRequest:
        return ControlRequest.arm(t_s, claim=self.claim)

    def release(self, t_s: float) -> ControlRequest:
        return ControlRequest(t_s, ControlRequest.RELEASE, claim=self.claim)

    def holds(self, lease_state: Any) -> bool:
        """Whether the robot's ``status["lease"]`` names this claim as the holder."""
        return isinstance(lease_state, dict) and lease_state.get("tag") == self.tag
