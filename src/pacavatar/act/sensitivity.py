"""Sensitivity control of the mattress interface, driven by the cognitive platform's prediction.

The paper says only that the associative weights "can be used for sensitivity control of the
interface". This is this project's reading (``docs/cognition.md``). Mode ``"on"`` is an adaptive
tremor filter; three switches add the uses of the platform's place-specific prediction
(``msgs.LeanPrediction``), each of which the experiment can ablate:

* ``use_prediction`` (a, the gate): a sustained lean change *toward* the lean the operator
  usually makes at this place is taken as intended even when it is below the tremor margin, so
  the filter opens as the operator turns into a known curve; a confident prediction that agrees
  with a calm lean passes it unfiltered. (Optionally, ``prediction_pull`` and
  ``dead_zone_per_rms`` hold an involuntary-looking lean at the habit; both are 0 by default:
  measured, they made the line-tracing worse, because the habit predicts the next second's lean
  less well than the filtered lean itself.)
* ``anticipation`` (b, shared control): from the second session on, a fraction of the turn lean
  earlier sessions made at the place the robot reaches after the operator's measured response
  time (``prior_ahead``: the model as the session started, ``nodes/cognition.py``) is added to
  the turn axis (feedforward; the operator keeps full authority over their own lean). In a first
  session: the lean change the association expects between here and that place (``ahead``) is
  added to the command, weighted by both confidences and by how close the slow lean is to the habit;
  never against a deliberate lean (an axis whose sustained deviation points the other way gets
  none; no axis is pushed across zero against the lean; bounded by ``max_anticipation``).
  With ``prior_from_samples`` that prior is not read from the association's weights but from the
  (place, lean) samples earlier sessions left (their kernel-weighted mean at the place code's width),
  confident ``n / (n + 1)`` after ``n`` passes over the place (``nodes/cognition.py``
  ``_prior_from_samples``; the cognition node reads the switch, ``nodes/assembly.py``). With
  ``prior_effective`` each sample's turn lean gets back what the feedforward added then
  (``SensitivityControl.fed_forward_nx``, kept by the cognition node with the sample): the steering the
  place took, which does not shrink where the operator lets the feedforward turn; with
  ``prior_agreement`` the confidence is the shrinkage ``m^2 / (m^2 + SE^2)`` with the pass-to-pass
  variance measured between the sessions that drove there (``n / (n + 1)`` again after one session).
* ``gaze_attention`` (c): with an attentional point, the place ahead is taken on the arc toward
  it (``target``, ``prior_target``) instead of straight on.

With all three False, mode ``"on"`` uses no prediction at all (the experiment's ``filter``). The
gain is 1 unless ``min_gain`` < 1: lowering it would lower the deviation by driving slower.

The filter is ``y += a (x - y)`` with ``a = 1 - exp(-2 pi f_c dt)`` and an adaptive cutoff
(one-euro-like, with the speed term replaced by the sustained deviation, which tremor does not
produce)::

    m    = LP_{deviation_cutoff_hz}(x - y)               sustained deviation (vector)
    hp   = x - LP_{tremor_split_hz}(x)                    tremor band
    r    = sqrt(LP_{tremor_envelope_hz}(|hp|^2))          tremor RMS (normalised lean units)
    k    = 1 - exp(-(r / calm_rms)^2)                     how involuntary the lean looks, 0..1
    drive = intent_gain * max(0, |m| - intent_floor - tremor_margin * r)    intended movement
          + agree_gain * c * exp(-|y - p|^2 / (2 agree_sigma^2)) * (1 - k)  (gate)
          + toward_gain * c * max(0, m . (p - y) / |p - y| - intent_floor)  (gate)
    f_c  = min_cutoff_hz + (max_cutoff_hz - min_cutoff_hz) * drive / (1 + drive)
    out  = y + anticipation  (above)

with ``c`` the prediction's confidence and ``p`` its lean. The session then drives equation (1)
with ``P = alpha * gain * (-nx + ny, nx + ny)``.

Mode ``"lowpass"`` is the experiment's baseline: a fixed first-order low-pass at
``lowpass_cutoff_hz``; ``equivalent_lowpass_cutoff_hz(mean_added_lag_s)`` gives the cutoff whose
lag equals the "on" mode's average added lag (``SensitivityControl.mean_added_lag_s``). Mode
``"off"`` is the identity.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

from pacavatar.msgs import LeanPrediction

__all__ = [
    "PriorSkill",
    "SensitivityConfig",
    "SensitivityControl",
    "SensitivityOutput",
    "equivalent_lowpass_cutoff_hz",
    "first_order_lag_s",
]


@dataclass(frozen=True)
class SensitivityConfig:
    """Parameters of the sensitivity control. Leans are normalised (-1..1), rates in Hz."""

    mode: Literal["off", "on", "lowpass"] = "on"
    min_cutoff_hz: float = 1.0  # cutoff while the lean looks involuntary
    max_cutoff_hz: float = 50.0  # cutoff for intended movement (a = 0.998 at 50 Hz sampling)
    deviation_cutoff_hz: float = 1.5  # low-pass of x - y that finds sustained deviations
    tremor_split_hz: float = 2.0  # high-pass corner of the tremor band
    tremor_envelope_hz: float = 0.5  # smoothing of the tremor power estimate
    intent_floor: float = 0.05  # sustained deviations below floor + margin * RMS are not intent
    tremor_margin: float = 0.6
    intent_gain: float = 60.0  # drive per unit of sustained deviation beyond the margin
    agree_gain: float = 20.0  # drive when a confident prediction agrees with the slow lean
    agree_sigma: float = 0.15  # how close to the prediction counts as agreeing
    calm_rms: float = 0.02  # tremor RMS scale of a calm lean (k = 1 - exp(-(r / calm_rms)^2))
    dead_zone_per_rms: float = 0.0  # dead zone around the prediction per unit tremor RMS
    max_dead_zone: float = 0.15  # upper bound of that dead zone
    min_gain: float = 1.0  # gain with full tremor at a confident place (1: never drive slower)
    prediction_pull: float = 0.0  # how far an involuntary-looking lean is pulled toward the habit
    toward_gain: float = 60.0  # drive per unit of sustained deviation toward the habit of the place
    use_prediction: bool = True  # (a) gate intended vs involuntary movement by the prediction
    anticipation: bool = True  # (b) blend in the prediction after the operator's reaction time
    gaze_attention: bool = True  # (c) anticipate toward the attentional point when there is one
    anticipation_gain: float = 1.0  # fraction of the anticipated lean change added
    max_anticipation: float = 0.3  # bound of the added lean change (normalised lean units)
    anticipation_sigma: float = 0.25  # how far the slow lean may be from the habit and still get it
    prior_feedforward: float = 0.7  # (b) fraction of earlier sessions' turn lean ahead added (x its confidence)
    prior_skill: bool = False  # (b) scale that feedforward by the prior's gain measured in this session (PriorSkill)
    prior_from_samples: bool = True  # (b) that prior from earlier sessions' (place, lean) samples (cognition)
    prior_effective: bool = True  # (b) those samples' lean plus what (b) fed forward then: the steering taken there
    prior_agreement: bool = False  # (b) its confidence from the agreement of the sessions (measured, not adopted)
    lowpass_cutoff_hz: float = 1.5  # "lowpass" mode cutoff (set from the "on" mode's lag)
    nominal_dt_s: float = 0.02  # step used when the clock does not advance (50 Hz control)

    def __post_init__(self) -> None:
        if self.mode not in ("off", "on", "lowpass"):
            raise ValueError(f"mode must be 'off', 'on' or 'lowpass', got {self.mode!r}")
        if not 0 < self.min_cutoff_hz <= self.max_cutoff_hz:
            raise ValueError("need 0 < min_cutoff_hz <= max_cutoff_hz")
        if self.lowpass_cutoff_hz <= 0 or self.nominal_dt_s <= 0:
            raise ValueError("lowpass_cutoff_hz and nominal_dt_s must be positive")
        if not 0 < self.min_gain <= 1:
            raise ValueError("min_gain must be in (0, 1]")
        if not 0.0 <= self.prior_feedforward <= 1.0:
            raise ValueError("prior_feedforward must be in [0, 1]")
        if self.anticipation_gain < 0 or self.max_anticipation < 0 or self.anticipation_sigma <= 0:
            raise ValueError("anticipation_gain and max_anticipation must be >= 0, anticipation_sigma > 0")


@dataclass(frozen=True, slots=True)
class SensitivityOutput:
    """The lean to drive equation (1) with, and how it was conditioned.

    ``nx``, ``ny``: conditioned lean (normalised); ``gain``: multiplies equation (1)'s alpha;
    ``dead_zone``: radius (normalised lean) of the dead zone around the prediction that was
    applied; ``smoothing``: ``1 - a`` of the first-order filter this step (0 = none).
    """

    nx: float
    ny: float
    gain: float
    dead_zone: float
    smoothing: float


def _alpha(cutoff_hz: float, dt_s: float) -> float:
    """Exact first-order discretisation: y += a (x - y), a = 1 - exp(-2 pi f_c dt)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def first_order_lag_s(cutoff_hz: float, dt_s: float) -> float:
    """Low-frequency delay (s) of y += a (x - y) with a = 1 - exp(-2 pi f_c dt): dt (1 - a) / a."""
    a = _alpha(cutoff_hz, dt_s)
    return dt_s * (1.0 - a) / a


def equivalent_lowpass_cutoff_hz(mean_added_lag_s: float, dt_s: float = 0.02) -> float:
    """Cutoff (Hz) of the discrete first-order low-pass whose lag is ``mean_added_lag_s``.

    Inverts ``first_order_lag_s``: a = dt / (lag + dt), f_c = -ln(1 - a) / (2 pi dt).
    """
    if mean_added_lag_s <= 0:
        return math.inf
    a = dt_s / (mean_added_lag_s + dt_s)
    return -math.log(1.0 - a) / (2.0 * math.pi * dt_s)


class PriorSkill:
    """How much of what the model from earlier sessions predicts comes true in this session,
    measured online and held out: the feedforward's reliability (``SensitivityConfig.prior_skill``,
    off by default: measured on seeds 5-9 it did not lower the deviation, ``docs/cognition.md``).

    Each time the feedforward reads the earlier sessions' turn lean ``p`` for the place the robot
    reaches after the operator's response time (``predict(due_s, p)``), the prediction waits until
    ``due_s``; then (``observe``) it is paired with the turn lean ``y`` the operator makes at that
    moment (their own, before any feedforward). ``gain = sum(p y) / sum(p^2)`` is the least-squares
    factor of the prior for those leans, against the predictor the feedforward replaces, zero (no
    feedforward): 1 when the operator then leans as predicted, 0 when their leans are unrelated to
    it, negative when they lean against it. ``reliability`` is the gain clipped to [0, 1], 1 before
    anything was scored. Held out: the prior is frozen when the session starts and each prediction
    is made before the lean it is scored against.

    ``skill = 1 - SSE_prior / SSE_constant`` (against the session's mean turn lean so far, as
    ``learn/scoring.py``'s constant) is kept for the record; it does not scale the feedforward.
    Measured on recorded sessions (``docs/cognition.md``), it was about 0 or negative also where the
    feedforward helps: the prior is a habit smoothed over the place fields, the operator's turn lean
    comes in bursts out of the dead zone, so the prior's squared error is large even when it points
    the right way at the right places; the gain asks only how much of it the operator then confirms."""

    def __init__(self, max_pending: int = 4096) -> None:
        self._pending: deque[tuple[float, float]] = deque(maxlen=max_pending)  # (due t_s, predicted nx)
        self.sum_py = 0.0
        self.sum_pp = 0.0
        self.sse_prior = 0.0
        self.sse_constant = 0.0
        self.n_scored = 0
        self._mean = 0.0
        self._n_seen = 0

    def predict(self, due_s: float, nx: float) -> None:
        """The prior's turn lean for the moment ``due_s`` (when the robot reaches the place ahead)."""
        self._pending.append((due_s, nx))

    def observe(self, t_s: float, nx: float) -> None:
        """The operator's turn lean at ``t_s``: scores the predictions due by then, then joins the mean."""
        q = self._pending
        while q and q[0][0] <= t_s:
            _, p = q.popleft()
            self.sum_py += p * nx
            self.sum_pp += p * p
            if self._n_seen:
                self.sse_prior += (nx - p) ** 2
                self.sse_constant += (nx - self._mean) ** 2
            self.n_scored += 1
        self._n_seen += 1
        self._mean += (nx - self._mean) / self._n_seen

    @property
    def gain(self) -> float:
        """``sum(p y) / sum(p^2)`` over the scored predictions (NaN before any nonzero one)."""
        return self.sum_py / self.sum_pp if self.sum_pp > 0.0 else math.nan

    @property
    def skill(self) -> float:
        """``1 - SSE_prior / SSE_constant`` over the scored predictions (NaN before any)."""
        if self.sse_constant <= 0.0:
            return math.nan
        return 1.0 - self.sse_prior / self.sse_constant

    @property
    def reliability(self) -> float:
        """The gain clipped to [0, 1]; 1 while nothing has been scored."""
        g = self.gain
        return 1.0 if math.isnan(g) else min(1.0, max(0.0, g))


class SensitivityControl:
    """Conditions the operator's lean before equation (1); ``step`` at the control rate."""

    def __init__(self, config: SensitivityConfig | None = None) -> None:
        self.config = config if config is not None else SensitivityConfig()
        self.reset()

    @property
    def mode(self) -> str:
        return self.config.mode

    def reset(self) -> None:
        """Forget the filter state (next step starts from the lean it is given)."""
        self._t_prev: float | None = None
        self._y = (0.0, 0.0)  # filter output
        self._m = (0.0, 0.0)  # sustained deviation LP(x - y)
        self._x_lp = (0.0, 0.0)  # LP(x) for the tremor band split
        self._p_hf = 0.0  # LP(|hp|^2)
        self._lag_sum_s = 0.0
        self._n = 0
        self.prior_skill = PriorSkill()  # the feedforward's reliability in this session (anticipation)
        self.fed_forward_nx = 0.0  # the turn lean (b) added at the last step (CognitionNode.follow_feedforward)

    @property
    def mean_added_lag_s(self) -> float:
        """Mean over filtered steps of the low-frequency lag dt (1 - a) / a, s (0 for "off")."""
        return self._lag_sum_s / self._n if self._n else 0.0

    @property
    def tremor_rms(self) -> float:
        """Current tremor RMS estimate (normalised lean units; "on" mode only)."""
        return math.sqrt(self._p_hf)

    def step(self, t_s: float, nx: float, ny: float, prediction: LeanPrediction | None = None) -> SensitivityOutput:
        """Condition one lean sample taken at ``t_s`` (s)."""
        c = self.config
        if c.mode == "off":
            self._n += 1
            return SensitivityOutput(nx, ny, 1.0, 0.0, 0.0)
        if self._t_prev is None:
            # first sample: the filters start at the lean itself (no start-up transient)
            self._t_prev = t_s
            self._y = (nx, ny)
            self._x_lp = (nx, ny)
            return SensitivityOutput(nx, ny, 1.0, 0.0, 0.0)
        dt = t_s - self._t_prev
        if dt <= 0.0:
            dt = c.nominal_dt_s
        self._t_prev = t_s
        if c.mode == "lowpass":
            a = _alpha(c.lowpass_cutoff_hz, dt)
            y = (self._y[0] + a * (nx - self._y[0]), self._y[1] + a * (ny - self._y[1]))
            self._y = y
            self._lag_sum_s += dt * (1.0 - a) / a
            self._n += 1
            return SensitivityOutput(y[0], y[1], 1.0, 0.0, 1.0 - a)
        return self._step_on(dt, nx, ny, prediction)

    def _step_on(self, dt: float, nx: float, ny: float, prediction: LeanPrediction | None) -> SensitivityOutput:
        c = self.config
        y0, y1 = self._y
        # sustained deviation m = LP(x - y): tremor averages out, an intended move does not
        a_m = _alpha(c.deviation_cutoff_hz, dt)
        m0 = self._m[0] + a_m * ((nx - y0) - self._m[0])
        m1 = self._m[1] + a_m * ((ny - y1) - self._m[1])
        self._m = (m0, m1)
        # tremor RMS r: power of the band above tremor_split_hz, smoothed
        a_s = _alpha(c.tremor_split_hz, dt)
        l0 = self._x_lp[0] + a_s * (nx - self._x_lp[0])
        l1 = self._x_lp[1] + a_s * (ny - self._x_lp[1])
        self._x_lp = (l0, l1)
        hp2 = (nx - l0) ** 2 + (ny - l1) ** 2
        self._p_hf += _alpha(c.tremor_envelope_hz, dt) * (hp2 - self._p_hf)
        r = math.sqrt(self._p_hf)
        involuntary = 1.0 - math.exp(-((r / c.calm_rms) ** 2))
        # the prediction (only with use_prediction): confidence c_p and agreement of the slow lean
        if c.use_prediction and prediction is not None and prediction.confidence > 0.0:
            conf = min(1.0, max(0.0, prediction.confidence))
            px, py = prediction.nx, prediction.ny
            dist2 = (y0 - px) ** 2 + (y1 - py) ** 2
            agree = conf * math.exp(-dist2 / (2.0 * c.agree_sigma**2))
        else:
            conf, px, py, agree = 0.0, 0.0, 0.0, 0.0
        # adaptive cutoff: intended movement and calm agreement open the filter
        intent = max(0.0, math.hypot(m0, m1) - c.intent_floor - c.tremor_margin * r)
        drive = c.intent_gain * intent + c.agree_gain * agree * (1.0 - involuntary)
        if conf > 0.0:
            # a sustained deviation toward the lean usually made here is taken as intended even
            # below the tremor margin: the filter opens as the operator turns into a known curve
            gx, gy = px - y0, py - y1
            g = math.hypot(gx, gy)
            if g > 1e-9:
                toward = max(0.0, (m0 * gx + m1 * gy) / g - c.intent_floor)
                drive += c.toward_gain * conf * toward
        cutoff = c.min_cutoff_hz + (c.max_cutoff_hz - c.min_cutoff_hz) * drive / (1.0 + drive)
        a = _alpha(cutoff, dt)
        y0 += a * (nx - y0)
        y1 += a * (ny - y1)
        self._y = (y0, y1)
        self._lag_sum_s += dt * (1.0 - a) / a
        self._n += 1
        # dead zone around the prediction, as wide as the tremor where the prediction is sure
        dead_zone = min(c.max_dead_zone, c.dead_zone_per_rms * conf * involuntary * r)
        o0, o1 = y0, y1
        if conf > 0.0 and c.prediction_pull > 0.0:
            # where the lean looks involuntary and no intended movement is under way, lean on the
            # habit of this place: the filtered lean is pulled toward it
            opened = c.intent_gain * intent / (1.0 + c.intent_gain * intent)
            pull = min(1.0, c.prediction_pull * conf * involuntary * (1.0 - opened))
            o0, o1 = o0 + pull * (px - o0), o1 + pull * (py - o1)
        if dead_zone > 0.0:
            v0, v1 = o0 - px, o1 - py
            n = math.hypot(v0, v1)
            shrink = max(0.0, n - dead_zone) / n if n > 0.0 else 0.0
            o0, o1 = px + shrink * v0, py + shrink * v1
        if c.anticipation and prediction is not None:
            r0, o1 = self._anticipate(o0, o1, y0, y1, m0, m1, intent, prediction, nx)
            self.fed_forward_nx, o0 = r0 - o0, r0
        else:
            self.fed_forward_nx = 0.0
        gain = 1.0 - (1.0 - c.min_gain) * conf * involuntary
        return SensitivityOutput(o0, o1, gain, dead_zone, 1.0 - a)

    def _anticipate(self, o0: float, o1: float, y0: float, y1: float, m0: float, m1: float,
                    intent: float, p: LeanPrediction, nx: float) -> tuple[float, float]:  # fmt: skip
        """Shared control. With a model from earlier sessions (``prior_*`` confidence > 0): the
        turn lean earlier sessions made at the place the robot reaches after the operator's
        response time (``prior_ahead``; ``prior_target`` toward the attentional point with
        ``gaze_attention``) is added to the turn axis, ``nx + w prior_nx`` with ``w =
        prior_feedforward c_prior exp(-|y - prior|^2 / (2 anticipation_sigma^2))``; the forward
        lean (speed) is left to the operator. Without one (a first session):
        the lean change the live association expects within the response time, ``w (ahead -
        here)``. Either way never against a deliberate lean: an axis whose sustained deviation
        points the other way gets none, and no axis is pushed across zero against the lean."""
        c = self.config
        t = self._t_prev if self._t_prev is not None else 0.0
        if c.prior_skill:
            self.prior_skill.observe(t, nx)  # the operator's own turn lean, before any feedforward
        gaze = c.gaze_attention and p.target_confidence > 0.0
        if gaze and p.prior_target_confidence > 0.0:
            bx, by, bc = p.prior_target_nx, p.prior_target_ny, p.prior_target_confidence
        elif p.prior_ahead_confidence > 0.0 and not gaze:
            bx, by, bc = p.prior_ahead_nx, p.prior_ahead_ny, p.prior_ahead_confidence
        else:
            bc = 0.0
        if bc > 0.0 and c.prior_feedforward > 0.0:
            # feedforward of the turn earlier sessions made ahead, on top of the operator's whole
            # lean (their corrections keep full authority); the forward lean (speed) is theirs alone
            d2 = (y0 - bx) ** 2 + (y1 - by) ** 2
            w = c.prior_feedforward * min(1.0, bc) * math.exp(-d2 / (2.0 * c.anticipation_sigma**2))
            if c.prior_skill:
                # scored when the robot is there (after the response time), against the lean made then
                if math.isfinite(p.reaction_s) and p.reaction_s > 0.0:
                    self.prior_skill.predict(t + p.reaction_s, bx)
                w *= self.prior_skill.reliability
            d0, d1 = w * bx, 0.0
        else:
            if gaze:
                fx, fy, fc = p.target_nx, p.target_ny, p.target_confidence
            else:
                fx, fy, fc = p.ahead_nx, p.ahead_ny, p.ahead_confidence
            if fc <= 0.0 or p.confidence <= 0.0:
                return o0, o1
            d2 = (y0 - p.nx) ** 2 + (y1 - p.ny) ** 2
            w = (
                c.anticipation_gain
                * min(1.0, fc)
                * min(1.0, p.confidence)
                * math.exp(-d2 / (2.0 * c.anticipation_sigma**2))
            )
            d0, d1 = w * (fx - p.nx), w * (fy - p.ny)
        n = math.hypot(d0, d1)
        if n > c.max_anticipation:
            d0, d1 = d0 * c.max_anticipation / n, d1 * c.max_anticipation / n
        if intent > 0.0:  # a deliberate lean change is under way: never push against it
            if d0 * m0 < 0.0:
                d0 = 0.0
            if d1 * m1 < 0.0:
                d1 = 0.0
        r0, r1 = o0 + d0, o1 + d1
        if r0 * o0 < 0.0:
            r0 = 0.0
        if r1 * o1 < 0.0:
            r1 = 0.0
        return r0, r1
