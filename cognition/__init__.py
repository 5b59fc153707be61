"""Dynamic neural fields for goal-directed imitation: the STS/PF/F5/PFC architecture of Erlhagen et al. 2006.

Pure numpy/scipy: no bus, no simulator. Modules, one idea each:

- params:       every number of the model, in frozen dataclasses, each justified.
- amari:        the sigmoids and Amari's bistability condition (MODEL.md section 3).
- layout:       fields, populations and their sites; the stacked state layout.
- couplings:    fixed population-to-population maps and the reinforcement-gated Hebbian weights (Eq. 3).
- engine:       the fast stacked forward-Euler step of Eq. 1 for all fields at once.
- reference:    a straightforward one-field-at-a-time implementation of the same equations (bench anchor).
- weights_file: versioned save/load of the learned weights.
- readout:      decisions (goal, grip, transport) and the model time each became a self-sustained peak.
- model:        the input API (evidence, task, cue, reinforcement) and `step(duration)`.
- trials:       input schedules in model time for the paper's experiments.
- sequence:     sequences of acts (issue 16): forgetting, the learned order, per-act decisions and timetables.
- batch:        many parameter sets at once: Eq. 1 and Eq. 3 on one (B, fields, n) array (model is its oracle).
- sweep:        the experiments as pass/fail checks over a batch; the parameter sets of a sweep.
- recording:    the snapshot file of a run's fields (written by the cognition service, read by figures).

Exceptions (cognition.errors): CognitionError
    +-- ParameterError   inconsistent parameters (e.g. not bistable)
    +-- InputError       malformed input through the public API
    +-- WeightsFileError unreadable or mismatching learned-weights file
"""

from cognition.errors import CognitionError, InputError, ParameterError, WeightsFileError
from cognition.model import Goal, Model
from cognition.params import ModelParams
from cognition.readout import Decision

__all__ = ["CognitionError", "InputError", "ParameterError", "WeightsFileError", "Goal", "Model", "ModelParams",
           "Decision"]
