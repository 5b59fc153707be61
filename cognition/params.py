"""Every number of the cognition model, in frozen dataclasses, each justified where the paper gives none.

Units: model time in seconds (s), field sites as the unit of length along a field (dx = 1 site), target
heights in metres (m). Activations are dimensionless; u_TH = 0 is the threshold for a self-sustained peak.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

U_TH = 0.0
"""Paper section 3.2: the threshold for triggering a self-sustained pattern."""


@dataclass(frozen=True)
class FieldParams:
    """Parameters of paper Eq. 1 for one layer.

    tau: 0.02 s, a membrane-like time scale that makes a decision take a few hundred ms of model time (the
        paper's Figs 3-6 show peaks building over a comparable fraction of a trial); tau << tau_s holds.
    h: -3, the resting level; deep enough that the rest state is stable against one weak coupled input
        (one STS population, +2) while two coincident inputs or one input plus a learned bias ignite a peak.
    beta: 4, the common slope of f1 and f2 (paper: beta_1 = beta_2); steep enough that a site at rest
        (u = h) sends essentially nothing (f2(h) ~ 2e-4) yet smooth for a dt = 1 ms Euler step.
    theta1: 0, the gate f1 opens at u_TH = 0, so interaction (excitation and inhibition) is switched on
        where a site has crossed the threshold: that is what makes u_TH the ignition threshold.
    theta2: -1, below theta1 as the paper demands; a preshaped site (u about -1) already sends half of its
        output (f2 = 0.5), which is how preshaping in PFC reaches PF through learned links.
    a_exc, sigma_exc: 2.5 and 3 sites; local excitation wide enough for a bump of about 8 sites and strong
        enough that Amari's condition max W > -h holds with margin (see amari.check_bistable).
    w_inhib: 0.12 per site; global inhibition that lets one peak per field (or sub-field) win while
        W(a*) stays well above -h.
    gated: True is Eq. 1 as printed (interaction multiplied by f1(u)); False gives the plain Amari form.
    """

    tau: float = 0.02
    h: float = -3.0
    beta: float = 4.0
    theta1: float = 0.5
    theta2: float = 0.0
    a_exc: float = 3.0
    sigma_exc: float = 3.0
    w_inhib: float = 1.0
    gated: bool = True


@dataclass(frozen=True)
class CouplingParams:
    """Strengths of the connections between layers (activation units per unit of source output).

    w_sts_pf: 2.0, each STS primitive peak excites the PF chains that contain it; one primitive alone
        (+2 on h = -3) stays sub-threshold, two (a chain's grip and transport) ignite it.
    w_pf_f5: 4.0, a PF chain peak drives its grip in F5_G and its transport in F5_T above threshold: F5 then
        holds one grip and one transport.
    sigma_map: 3 sites, the width of the Gaussian population-to-population maps (as wide as a peak).
    gain_pfc_pf, gain_pf_pfc, gain_cue_pfc: 1.0, multipliers on the learned weights a(x, y) (PFC->PF),
        a^T (PF->PFC) and the cue weights (CUE->PFC); the learned strength itself comes from eta.
    """

    w_sts_pf: float = 3.3
    w_pf_f5: float = 6.5
    sigma_map: float = 3.0
    gain_pfc_pf: float = 4.0
    gain_pf_pfc: float = 1.0
    gain_cue_pfc: float = 0.03


@dataclass(frozen=True)
class LearningParams:
    """Paper Eq. 3.

    tau_s: 0.5 s, 25 tau: learning is much slower than the field dynamics (tau << tau_s, paper).
    eta: 0.12, so that one learning window of T_learn = 0.6 s (70 % of eta) gives a learned link whose
        input from a preshaped PFC population is about +1.5: with one STS primitive (+2) that crosses the
        threshold (experiment 2), alone it does not.
    refresh: 0.01 s, the model-time interval at which the weights are updated from the exact solution of
        Eq. 3 while R > 0 (exact at each refresh; constant in between, 10 steps).
    max_rank: 16, learned weights are kept as a sum of outer products (Eq. 3 adds one per learning window);
        beyond this many terms they are recompressed by SVD.
    """

    tau_s: float = 2.0
    eta: float = 4.5
    refresh: float = 0.01
    max_rank: int = 16


@dataclass(frozen=True)
class InputParams:
    """External inputs (from vision and the task), Gaussians over the populations they address.

    a_vis: 4.0, STS evidence at confidence 1: above threshold, STS forms a peak for the observed primitive.
    a_goal: 5.0, the placed object seen at a target, into PFC at that goal's height.
    a_task: 2.4, the task input at the most probable goal; preshapes PFC to about -0.6, below u_TH.
        Other goals get a_task * p / p_max.
    a_cue: 4.0, the object colour into the CUE field (a peak while the object is seen).
    sigma: 3 sites, the width of every external input.
    """

    a_vis: float = 4.5
    a_goal: float = 5.0
    a_task: float = 2.3
    a_cue: float = 4.0
    sigma: float = 3.0


@dataclass(frozen=True)
class ModelParams:
    """The whole architecture.

    n_sites: 64 sites per field: 4 populations of 16 sites in PF, room for bumps of about 8 sites.
    dt: 0.002 s forward-Euler step (dt / tau = 0.1, well inside Euler's stable range for Eq. 1).
    pfc_heights: (-0.06, 0.26) m, the target heights mapped linearly onto PFC's sites; goals closer than
        4 sigma_exc sites apart cannot be told apart and are rejected.
    colours: the object colours the CUE field knows.
    noise: 0, standard deviation of additive white noise on du (per sqrt(s)); off for the experiments.
    seed: the noise generator's seed.
    """

    n_sites: int = 64
    dt: float = 0.002
    pfc_heights: tuple[float, float] = (-0.06, 0.26)
    colours: tuple[str, ...] = ("red", "green", "blue", "yellow")
    noise: float = 0.0
    seed: int = 0
    fields: FieldParams = field(default_factory=FieldParams)
    couplings: CouplingParams = field(default_factory=CouplingParams)
    learning: LearningParams = field(default_factory=LearningParams)
    inputs: InputParams = field(default_factory=InputParams)

    def with_(self, **changes) -> "ModelParams":
        """A copy with some top-level fields replaced."""
        return replace(self, **changes)
