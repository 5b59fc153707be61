"""Every number of the cognition model, in frozen dataclasses, each justified where the paper gives none.

Units: model time in seconds (s), field sites as the unit of length along a field (dx = 1 site), target
heights in metres (m). Activations are dimensionless, in units of UNIT (below); u_TH = 0 is the threshold
for a self-sustained peak.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

U_TH = 0.0
"""Paper section 3.2: the threshold for triggering a self-sustained pattern."""

UNIT = 4.0
"""The activation unit: h, theta_i, A, w_inhib, every input and every coupling weight below are written as
a number times UNIT, beta as a number divided by it; the reasoning in the docstrings uses the numbers in
units of UNIT. Eq. 1 is invariant under u -> s u, h -> s h, S -> s S, w -> s w, theta -> s theta,
beta -> beta / s (f_i(u) and every decision unchanged, Eq. 3 untouched), so the unit changes nothing but
the margins against field noise, which is absolute: the engine adds (noise / tau) dW whatever the scale.
Measured (mirrorfield sweep --noise): with UNIT = 1 a stationary noise spread of 0.125 already breaks
training in half the seeds; every margin scales with UNIT while the noise does not, so UNIT = 4 makes
the spread 0.25 of issue 12 act like 0.0625 at UNIT = 1 (all checks pass in 31 of 32 seeds at 0.083)."""


@dataclass(frozen=True)
class FieldParams:
    """Parameters of paper Eq. 1, shared by every layer (the paper gives one equation for all of them).

    Measured with these numbers (tests/cognition/test_dynamics.py): a Gaussian input (sigma 3 sites) of
    amplitude <= 2.6 on the resting field settles at max u <= -0.4 and leaves nothing behind; >= 2.8 ignites
    a peak that sustains itself after the input is gone. So the ignition threshold sits just below u_TH = 0.

    tau: 0.02 s, a decision takes some 0.05-0.3 s of model time after its evidence arrives; tau << tau_s.
    h: -3, the resting level: one coupled input (+2) keeps a population at -1, well below threshold; two
        coincident ones (+4), or one plus a learned bias, ignite it.
    beta: 4, the common slope of f1 and f2 (paper: beta_1 = beta_2); a site at rest sends f2(h) ~ 6e-6.
    theta1: 0.5 and theta2: 0, theta1 > theta2 as the paper demands. With theta2 = 0 a sub-threshold
        (preshaped, u ~ -0.7) site sends only f2 ~ 0.06, so Hebbian learning (Eq. 3 uses f2 of the relaxed
        state) hardly associates the goal that was merely preshaped; the gate f1 opens just above u_TH, so
        the interaction switches on where a site has crossed the threshold.
    a_exc, sigma_exc: 3.3 and 3 sites; Amari: a* = 4.6 sites, max W = 6.25 > -h = 3 (margin 3.25), stable
        bump width 9.4 sites: four chains fit PF's 64 sites (16 each) without their peaks touching.
        Why 3.3 and not the 3.0 the inputs are written at (WRITTEN_AT): in the layers that integrate Eq. 1
        as printed (STS, F5, CUE) the interaction is multiplied by f1(u), which opens only near theta1, so
        a bump's edge sits at theta1 rather than at u_TH and a self-sustained peak needs max W + h > theta1
        (cognition.amari.gated_margin), not Amari's max W + h > 0. At A = 3.0 that margin is 1.77 UNIT,
        less than the corner of the joint +-15 % box takes from it (about 3.4: A 1.46, sigma 0.79, w_inhib
        0.67, h 0.45), and 6.8 % of 1,000 box points lost the gated layers' peak (Fig. 3A: no memory of
        the seen grasp, issue 12). A = 3.3 raises it to 2.75 UNIT; measured (`mirrorfield sweep --box 0.15`,
        ModelParams operating region) the box's regime failures drop from 6.8 % to 0.4 % of 1,000. The plain layers
        (PF, PFC) keep Amari's margin, larger still. Costs, measured: at h -25 % Fig. 3B's speed-up ratio
        is 0.504 against the 0.5 required (0.491 at A = 3.0: a larger A lowers the plain PFC's own ignition
        level, which bounds the preshape's head start, InputParams.a_task), and "late" fails a little more
        often around the shipped set (A +25 %, w_sts_pf +25 %, gain_pfc_pf -50 %).
    w_inhib: 1.0 per site; a full peak (about 8 sites) inhibits its competitor by about 8, more than a
        competing peak's margin, so each field (or sub-field) holds one peak: a newer, stronger input
        switches it, a weaker one is suppressed (Fig. 3A).
    gated: True is Eq. 1 as printed (interaction multiplied by f1(u)); False gives the plain Amari form.
    """

    tau: float = 0.02
    h: float = -3.0 * UNIT
    beta: float = 4.0 / UNIT
    theta1: float = 0.5 * UNIT
    theta2: float = 0.0 * UNIT
    a_exc: float = 3.3 * UNIT
    sigma_exc: float = 3.0
    w_inhib: float = 1.0 * UNIT
    gated: bool = True


WRITTEN_AT = FieldParams(a_exc=3.0 * UNIT)
"""The field parameters at which every input and coupling number below is written (ModelParams.reference
defaults to it): the shipped fields but A = 3.0 UNIT. The shipped A (3.3, FieldParams.a_exc) gives the gated
layers their margin; the numbers keep the meaning they were measured with (fractions of each field's
threshold distance T and of its peak at A = 3.0, cognition.scales), and enter Eq. 1 rescaled to the shipped
fields' own scales."""


@dataclass(frozen=True)
class CouplingParams:
    """Strengths of the connections between layers.

    Fixed maps are unit-height Gaussians at the target population times the source field's output pooled
    with a unit-mass Gaussian at the source population; a self-sustained peak pools to about 0.76, a driven
    one too (cognition.scales.FieldScale).
    w_sts_pf: 2.3, so one STS primitive peak gives its chains about +1.75 (PF, a plain field, ignites for a
        held input above T = 2.04, cognition.scales) and a chain whose grip and transport are both seen
        gets +3.5 and ignites (experiment 1: PG + AT -> PG-AT); one primitive plus the expectation of means
        (a_expect, at most +1) ignites its learned chain (experiment 2). Its window is set by those two
        ratios to T, not by h (both scale with T): swept at the shipped fields, 0.6x-1.25x keep every
        check, 1.5x lets one primitive decide a chain (tests/cognition/test_region.py); 2.3 sits near the
        window's geometric centre and keeps a less expected goal's chain inferable from one primitive
        (tests/cognition/test_cue_and_memory.py: 2.0 does not).
    w_pf_f5: 6.5, a PF chain peak gives its grip in F5_G and its transport in F5_T well above threshold: F5
        then holds one grip and one transport.
    sigma_map: 3 sites, the width of those maps (as wide as a peak).
    gain_pfc_pf: 3.5 on a(x, y) from PFC to PF: from a goal peak its learned chain gets +20 or more, so a
        goal that is seen, or inferred, decides PF (experiment 3). Swept: 2.5-4.5 keep every experiment.
    gain_pf_pfc: 0.5 on a^T from PF to PFC: a chain peak gives its goal about +2.5, igniting it from the
        preshaped level (experiment 2: FG-BT, then the low goal), yet far less than the placed object seen
        (a_goal), so a goal seen later still wins over one inferred. Swept: 0.3 as good; 0.8 keeps the
        experiments but a late-seen goal then only ties with the inferred one.
    gain_cue_pfc: 0.3 on the cue weights a(x, y) from CUE to PFC (learned by Eq. 3 like PFC <-> PF, on the
        slower LearningParams.tau_s_cue): after the cue experiment's three pairings a colour lifts its
        goal enough to ignite it, preshaped, from the colour alone; after one pairing (training shows red
        with the high goal, then again with the low one) it does not, and a colour seen with both goals
        nets about zero after balance (below). Swept: 0.4x-1.25x keep every check but the cue (0.4x: three
        pairings no longer decide), 2x lets one pairing decide (training fails).
    cue_balance: 0.5, the cue projection is balanced: its input is a f2(CUE) minus a uniform inhibition of
        0.5 times its excitation at one goal (cognition.model.cue_balance_per_site). Why: Eq. 3 keeps a
        colour paired with the high goal, then the low one, linked to both (0.78 and 1.0), each as strongly
        as a colour seen with one goal only, so without balance a gain that lets a predictive colour
        decide also lets a colour paired with both goals ignite the more recent one before anything is
        seen (measured: every gain_cue_pfc from 0.07 up breaks training or the quiet trial, every gain
        below leaves the cue without effect). With balance the projection carries the contrast between
        a colour's goals: the prediction, not the co-occurrence.
    """

    w_sts_pf: float = 2.3 * UNIT
    w_pf_f5: float = 6.5 * UNIT
    sigma_map: float = 3.0
    gain_pfc_pf: float = 3.5 * UNIT
    gain_pf_pfc: float = 0.5 * UNIT
    gain_cue_pfc: float = 0.3 * UNIT
    cue_balance: float = 0.5


@dataclass(frozen=True)
class LearningParams:
    """Paper Eq. 3, tau_s da/dt = R (-a + eta f2(u1_bar) f2(u2_bar)).

    tau_s_cue: 10 s, the cue link's own tau_s (the same Eq. 3, five times slower). Why: with tau_s the
        colour's link after one pairing is 0.22 eta and after three (decaying in between) 0.34 eta, a
        1.5:1 window between "one pairing must not decide" (training, where one colour is seen with both
        goals) and "three must" (the cue experiment): every +25 % of the cue gain, eta, or A broke
        training. Slow learning accumulates almost linearly, 0.049 eta after one pairing and 0.126 eta
        after three (2.6:1), so a colour predicts a goal through consistency across demonstrations.
    tau_s: 2.0 s, 100 tau (tau << tau_s, paper). Eq. 3 makes every weight decay while R = 1, so the window
        (0.5 s, trials.TrialTiming) must be short against tau_s: a link learned in one trial keeps
        exp(-0.25) = 78 % while the next trial learns another.
    eta: 4.5, so one window gives eta (1 - exp(-0.25)) = 1.0: the learned c ~ 1 the gains are tuned for.
        Swept: 3.5 and 6 keep every experiment (at 6 a goal seen late only ties with the inferred one).
    refresh: 0.02 s (1 % of tau_s), the model-time interval at which the weights are updated from the
        exact solution of
        Eq. 3 while R > 0 (exact at each refresh, constant for the 10 steps in between).
    max_rank: 16, learned weights are kept as a sum of outer products (Eq. 3 adds one per learning window);
        beyond this many terms they are recompressed by SVD.
    """

    tau_s: float = 2.0
    tau_s_cue: float = 10.0
    eta: float = 4.5
    refresh: float = 0.02
    max_rank: int = 16


@dataclass(frozen=True)
class InputParams:
    """External inputs (from vision and the task), Gaussians over the populations they address.

    a_vis: 4.5, STS evidence at confidence 1: ignites a peak that outlasts the evidence (the grasp stays
        represented while the transport is occluded).
    a_goal: 12.0, the placed object seen at a target, into PFC at that goal's height: strong enough that a
        goal seen after another was inferred (and holds a peak) takes over (8 is not; 16 works too).
    a_task: 1.7, the task input at the most probable goal; PFC (plain form) ignites above about +2.1, so the
        goals are preshaped to about -1.3, below u_TH; other goals get a_task * p / p_max. Swept: 1.5
        keeps every experiment; 1.9 lets preshaped goals and their chains ignite each other.
        It enters Eq. 1 as a share of PFC's threshold distance T (cognition.scales), not of the distance from
        rest to u_TH (-h). Why: the plain PFC's own interaction ignites it about 1 UNIT below u_TH whatever
        h (-h - T = 1.05, 1.00, 0.97 UNIT at h x0.75, x1, x1.25; 1.2 where beta is 13 % low), so "close to,
        but below, that threshold" (MODEL.md) can only mean below that ignition level: the preshape covers
        0.83 of the way from rest to where the field ignites itself. Its head start towards u_TH, the share
        0.83 T / -h of the way from rest, is then 0.56 at the shipped set but 0.45 at h -25 %, where the
        room T / -h is 0.54; Fig. 3B's half time needs about 0.45 (measured: the three points of the joint
        +-15 % box that miss Fig. 3B are its three lowest shares, 0.439-0.444; 0.451 passes, and h -25 % at
        0.447 misses with a speed-up ratio of 0.504). Measured alternatives, each the identity at the
        shipped set (issue 12; tests/cognition/test_region.py, test_scales.py): keeping the share of -h
        (x1.24 at h -25 %) crosses T there, the task input alone ignites PFC (out of the regime), and at h
        +25 % (x0.90) the cue no longer decides: 21 of the 24 one-at-a-time sets; the geometric centre of
        the two rules (x1.12 at h -25 %) lifts the preshaped goal to h + T, where the field ignites itself
        (-1.03 UNIT in training's second trial), and its learned chain ignites from the task input
        (training, quiet and experiment 2 fail): 22 of 24. At h -25 % only x1.01-1.06 hold every paper
        check, a window of a few per cent that no rule for the preshape selects: the edge is the plain
        field's ignition level, not the task input's scale.
    a_expect: 1.0, the task's expectation of means (paper: "the robot's expectation about possible goals
        and means"): each task goal preshapes the PF chains learned for it, through a(x, y) from the goal's
        PFC site (unit mass), times p / p_max, normalised so the strongest learned chain gets a_expect: the
        expectation says which means were learned for a goal, not how often (Eq. 3 lets a link grow with
        every repetition, towards eta / (1 + decay) = 2.5 for a pair seen every other trial, and unnormalised
        the expectation of a goal trained three times ignited its chain from the task input alone, before
        anything was seen: measured in a stack run of cue-inference). With one STS primitive (+1.6) it
        crosses PF's threshold (experiment 2), alone it does not. Swept: 0.7-1.3 keep every experiment.
    a_cue: 4.0, the object colour into the CUE field (a peak while the object is seen).
    sigma: 3 sites, the width of every external input.
    evidence_floor: 0.5, evidence seen with confidence c enters at a * (0.5 + 0.5 c): whatever vision
        reports as seen drives its population at least half-way (vision calls verdicts under 0.5
        "uncertain", and STS must still ignite for a verdict of 0.5: 4.5 * 0.75 = 3.4 > 2.8), while the
        confidence still orders competing evidence.
    """

    a_vis: float = 4.5 * UNIT
    a_goal: float = 12.0 * UNIT
    a_task: float = 1.7 * UNIT
    a_cue: float = 4.0 * UNIT
    a_expect: float = 1.0 * UNIT
    sigma: float = 3.0
    evidence_floor: float = 0.5


@dataclass(frozen=True)
class ModelParams:
    """The whole architecture.

    n_sites: 64 sites per field: 4 populations of 16 sites in PF, room for bumps of about 8 sites.
    dt: 0.002 s forward-Euler step (dt / tau = 0.1, well inside Euler's stable range for Eq. 1).
    pfc_heights: (-0.06, 0.26) m, the target heights mapped linearly onto PFC's sites; goals closer than
        4 sigma_exc sites apart cannot be told apart and are rejected.
    colours: the object colours the CUE field knows: the twin's object palette (twin.scenario.COLORS, which
        vision reports from and the cognition service passes in), so vision and CUE agree on the colour set.
    noise: 0, standard deviation of additive white noise on du (per sqrt(s)); off for the experiments.
    seed: the noise generator's seed.
    plain_fields: ("PF", "PFC"), the named variant "plain PF and PFC": these two layers integrate the plain
        Amari form (no f1 gate; MODEL.md allows it), STS, F5 and CUE Eq. 1 as printed. Why: with the gate,
        global inhibition only reaches sites above theta_1, so an alternative whose input is above threshold
        ignites whatever its competitors do; experiment 3 then ends with both chains and both goals active
        and the cue cannot select a goal. Measured (`mirrorfield sweep --form printed`): with the gate in
        every layer experiment 3 and the cue experiment fail at all 30 points of gain_pfc_pf 7-21 x a_goal
        32-64 and at all 5 of h = -12.8 .. -11.2 (UNIT = 4), while the other checks pass at most of them.
        Ungated, a layer's global inhibition reaches alternatives still below threshold: one chain and one
        goal win, a stronger new input (the placed object seen) can displace an inferred goal, and the
        losers' f2 stays near 0, so Eq. 3 does not associate them.
    reference: the field parameters at which the input and coupling numbers are written (None:
        WRITTEN_AT, the shipped fields with A = 3.0 UNIT); each enters Eq. 1 scaled to the fields' own
        threshold distance and peak relative to this reference (cognition.scales), so a sweep of `fields.*`
        keeps every strength at the same fraction of its target's threshold, and the shipped A = 3.3
        (FieldParams.a_exc) gets the numbers at the fractions they were measured at.
    operating region (issue 12; tests/cognition/test_region.py pins the edges), with every input and
        coupling normalised to its field's scales (cognition.scales: fixed maps to the window between a
        driven and a driven plus a held source peak, learned links from PFC and PF also to a preshaped
        site's leak), the cue link on tau_s_cue and w_sts_pf = 2.3, A = 3.3 UNIT (numbers written at 3.0).
        `mirrorfield sweep --box 0.15 --samples 1000`: the paper's checks (Fig. 3A/B, training, quiet,
        experiments 1-3, cue) hold in 99.2 % (Wilson 95 %: 98.4-99.6 %); 0.4 % leave the bistable regime
        (the gated layers hold no peak: A low with -h and w_inhib high), 0.3 % miss Fig. 3B's speed-up (h
        near -15 %, i.e. rest nearer u_TH, with beta low: the box's three smallest preshape head starts,
        InputParams.a_task), 0.1 % fail training (beta and sigma low, w_inhib high). Every check with
        "late" (a goal seen after another was inferred still overrides): 61.5 %. One at a time (`--around
        0.25`): 22 of 24; A -25 % leaves the regime (the gated layers hold no peak: gated margin max W + h -
        theta1 = 0.11 UNIT, below the +0.2 a peak needs, a property of the fields alone that no input or
        coupling scale can restore; the regime check says so) and h -25 % misses Fig. 3B by a hair (speed-up
        ratio 0.504 against 0.5; rest nearer u_TH: the preshape's head start is bounded by the plain PFC's
        own ignition level, and no rule for the task input that is the identity at the shipped set passes
        it, InputParams.a_task); every check with "late" holds in 15 of 24 ("late" fails at h +-25 %, beta
        +25 %, A +25 %, w_inhib -25 %, w_sts_pf +25 %, gain_pf_pfc +25 %, eta +25 %). Noise of
        stationary spread 0.25 (`--noise 0.25 --seeds 64`): every check, "late" included, in 64 of 64 seeds.
        Re-measured on main a345fa9 (the batched engine's Box-Muller noise included): the same 22 of 24,
        99.2 % of the box ("late" 61.9 %, every check 61.5 %) and 64 of 64 seeds.
    operating region at A = 3.0 UNIT (before the regime fix, kept for the record): the box's paper checks
        held in 92.7 % of 1000 (Wilson 90.9-94.2 %); 6.8 % left the bistable regime (gated margin below
        about +0.2 UNIT, driven by A and sigma low, w_inhib and -h high), and of the 93.2 % in it 99.5 %
        passed; "late" 56.2 %. One at a time 23 of 24 (A -25 % out of the regime: Amari, max W 11.7 < -h
        12), "late" 18 of 24; noise 0.25: 64 of 64 seeds. Before the window and leak normalisation: 81.8 %
        of the same 1000 (87.8 % of those in the regime: one STS primitive decided a chain where the held
        STS peak is narrow, or the learned chain and goal ignited from the task input where beta or A is
        low); before any normalisation: 14 of 24 and 10.8 % of 1000.
    operating region, before the normalisation (issue 12, kept for the record). `mirrorfield sweep --around
        0.25`: 14 of the 24 one-at-a-time +-25 % sets hold every check; theta_1, sigma, w_pf_f5,
        gain_pfc_pf and gain_pf_pfc hold at both ends, w_inhib, w_sts_pf, the cue gain and eta at one
        (+25 % of w_sts_pf, the cue gain or eta, -25 % of w_inhib let one primitive or one pairing decide:
        training fails); h holds only within about -3.1 .. -3.0 UNIT, A within about +-10 % and beta not
        below its value. The reason is arithmetic: h and the inputs add in Eq. 1, so the ignition threshold
        moves one for one with h, and a layer that must ignite for two inputs but not for one (PF for grip
        and transport, or grip and the expectation) cannot hold that for a threshold range wider than 2:1,
        which h +-25 % already is (-3.75 .. -2.25 UNIT; with the ignition point about 0.9 UNIT below u_TH the
        input threshold spans 1.35 .. 2.85 UNIT, 2.1:1). In the joint
        +-15 % box (`--box 0.15 --samples 1000`) every check held in 10.8 %. Field noise of stationary
        spread 0.25 keeps every check (64 of 64 seeds).
    """

    n_sites: int = 64
    dt: float = 0.002
    pfc_heights: tuple[float, float] = (-0.06, 0.26)
    colours: tuple[str, ...] = ("red", "green", "blue")
    noise: float = 0.0
    seed: int = 0
    plain_fields: tuple[str, ...] = ("PF", "PFC")
    fields: FieldParams = field(default_factory=FieldParams)
    couplings: CouplingParams = field(default_factory=CouplingParams)
    learning: LearningParams = field(default_factory=LearningParams)
    inputs: InputParams = field(default_factory=InputParams)
    reference: FieldParams | None = None

    def with_(self, **changes) -> "ModelParams":
        """A copy with some top-level fields replaced."""
        return replace(self, **changes)
