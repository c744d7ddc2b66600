"""RTMCT configurations: horizons, classes, neighbour radii and reference speed scales.

A config names the target classes it predicts (``ObjectClass`` values, in the order of the model's class-specific
layers); the robot is always one extra *neighbour* class after them. Figures for CODa and the wheelchair are the
paper's (see ``../shared/reference/seed_code_facts.md``, RTMCT).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

from perception.core.classes import CLASS_NAMES, ObjectClass
from perception.core.numbers import is_finite_number

# The 7 motion modes of the reference trajectories: (speed factor, turn factor). Stationary, slow forward, fast forward,
# slight left / right, sharp left / right (the turns at half speed). Each reference is two stages of one mode each.
MOTION_MODES: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (1.0, 0.0),
    (2.0, 0.0),
    (1.0, 0.25),
    (1.0, -0.25),
    (0.5, 0.5),
    (0.5, -0.5),
)


# largest accepted value of each integer field read from a file (far above any real config)
_INT_LIMITS = {
    "obs_len": 1000,
    "pred_len": 1000,
    "min_obs": 1000,
    "max_neighbors": 1024,
    "d_model": 4096,
    "num_heads": 64,
    "ffn_dim": 16384,
    "num_layers": 64,
}


def _check_field(key: str, annotation: str, value) -> None:
    """Type (and for the sizes, range) of one field of a config dict, against its annotation."""
    ok = {
        "str": lambda v: isinstance(v, str),
        "bool": lambda v: isinstance(v, bool),
        "float": is_finite_number,
        "int": lambda v: isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= _INT_LIMITS.get(key, 10**6),
        "tuple[float, ...]": lambda v: isinstance(v, list | tuple) and all(is_finite_number(x) for x in v),
        "tuple[ObjectClass, ...]": lambda v: (
            isinstance(v, list | tuple)
            and all(isinstance(x, int) and not isinstance(x, bool) and x in set(map(int, ObjectClass)) for x in v)
        ),
    }[annotation]
    if not ok(value):
        raise ValueError(f"RTMCT config: field {key!r} is not a valid {annotation} (got {value!r})"[:300])


@dataclass(frozen=True)
class RTMCTConfig:
    name: str
    obs_len: int  # observed frames, the current one included
    pred_len: int  # predicted frames
    dt: float  # seconds between frames
    classes: tuple[ObjectClass, ...]  # predicted classes, in the order of the class-specific layers
    radii: tuple[float, ...]  # metres, neighbour radius per class of `classes`
    robot_radius: float  # metres, neighbour radius of the robot (the extra neighbour class)
    speed_scale: tuple[float, ...]  # metres per frame at speed factor 1, per class of `classes`
    min_obs: int = 2  # T_min: valid observed frames a history needs (the current one and the one before)
    max_neighbors: int = 16  # neighbour slots per agent; the nearest (by minimum distance) are kept
    d_model: int = 128
    num_heads: int = 4
    ffn_dim: int = 256
    num_layers: int = 2
    dropout: float = 0.1
    sentinel: float = 1e9  # metres, value of a missing neighbour position
    # Heads predict offsets from the (learned) reference of their mode instead of absolute positions (the released
    # code). Same capacity; converges faster on a CPU budget: zara1 val after 300 steps, best-of-20 ADE/FDE
    # 0.335/0.514 with offsets vs 0.383/0.663 absolute. False restores the released behaviour.
    residual: bool = True
    # Neighbour reciprocal values are clipped to +-reciprocal_max (0: no clip, as in the paper). A neighbour coordinate
    # near 0 (straight ahead, beside) gives 1/1e-4 = 1e4 otherwise, which swamps the attention memory.
    reciprocal_max: float = 0.0
    smooth_l1_beta: float = 1.0  # metres, SmoothL1 transition of the trajectory loss (PyTorch default)
    # Divide the agent's history and references by its class speed scale before encoding, and scale the head's offsets
    # back: every class then sees inputs of similar magnitude (pedestrians move ~10x less per frame than cars).
    scale_inputs: bool = False
    # Winner-take-all by the *prediction* closest to the truth instead of the closest reference (paper Eq. 1). With
    # references built for CODa's 2.4 s, most 1.2 s pedestrian futures share one winning reference: modes barely spread.
    winner_by_prediction: bool = False
    # Score target only (the regression winner stays the paper's closest reference): the mode whose *prediction* is
    # closest to the truth. The paper trains the score of the reference winner, a mode whose prediction is not always
    # the best one; the best-of-1 figure ranks predictions, so the score should name the best prediction.
    score_by_prediction: bool = False
    # Start the trajectory head at zero (``residual`` only): every mode predicts its reference at initialisation, so an
    # anchored model starts with constant velocity as one of its modes instead of a random offset from it.
    zero_init_offsets: bool = False
    # References anchored to the agent (a deviation from the paper's fixed per-class scale, measured gain in
    # docs/prediction.md): every reference is scaled by the agent's own last displacement (metres per frame, at least
    # speed_floor of its class) and turned to its current heading, so reference (1, 0)-(1, 0) is exactly constant
    # velocity and the learned offsets are in units of the agent's own speed. History and neighbours are turned with it;
    # the history is divided by the same scale and the scale itself (over the class speed scale) is one more input.
    # Replaces scale_inputs.
    anchor: bool = False
    speed_floor: tuple[float, ...] = ()  # metres per frame, per class of `classes`: the smallest anchor scale

    def __post_init__(self):
        n = len(self.classes)
        if n == 0:
            raise ValueError(f"RTMCTConfig {self.name!r}: classes is empty")
        if len(self.radii) != n or len(self.speed_scale) != n:
            raise ValueError(
                f"RTMCTConfig {self.name!r}: radii ({len(self.radii)}) and speed_scale ({len(self.speed_scale)}) "
                f"need one value per class ({n})"
            )
        if self.anchor and len(self.speed_floor) != n:
            raise ValueError(
                f"RTMCTConfig {self.name!r}: anchor needs one speed_floor per class ({n}), got {self.speed_floor!r}"
            )
        if self.anchor and min(self.speed_floor) <= 0:
            raise ValueError(f"RTMCTConfig {self.name!r}: speed_floor must be > 0, got {self.speed_floor!r}")
        if self.anchor and self.scale_inputs:
            raise ValueError(f"RTMCTConfig {self.name!r}: anchor replaces scale_inputs; set only one of them")
        if self.obs_len < self.min_obs or self.pred_len < 2 or self.pred_len % 2:
            raise ValueError(
                f"RTMCTConfig {self.name!r}: need obs_len >= min_obs and an even pred_len >= 2, "
                f"got obs_len={self.obs_len}, min_obs={self.min_obs}, pred_len={self.pred_len}"
            )

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @property
    def robot_slot(self) -> int:
        """Neighbour-class index of the robot (after the target classes)."""
        return len(self.classes)

    @property
    def num_modes(self) -> int:
        return len(MOTION_MODES) ** 2

    def class_slot(self, label: int) -> int:
        """Index of an ``ObjectClass`` value in ``classes``; ValueError for a class this config does not predict."""
        for slot, c in enumerate(self.classes):
            if int(c) == int(label):
                return slot
        known = ", ".join(f"{int(c)} ({CLASS_NAMES[int(c)]})" for c in self.classes)
        raise ValueError(f"RTMCT config {self.name!r}: unknown class label {label!r}; this model predicts {known}")

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "obs_len": self.obs_len,
            "pred_len": self.pred_len,
            "dt": self.dt,
            "classes": [int(c) for c in self.classes],
            "radii": list(self.radii),
            "robot_radius": self.robot_radius,
            "speed_scale": list(self.speed_scale),
            "min_obs": self.min_obs,
            "max_neighbors": self.max_neighbors,
            "d_model": self.d_model,
            "num_heads": self.num_heads,
            "ffn_dim": self.ffn_dim,
            "num_layers": self.num_layers,
            "dropout": self.dropout,
            "sentinel": self.sentinel,
            "residual": self.residual,
            "reciprocal_max": self.reciprocal_max,
            "smooth_l1_beta": self.smooth_l1_beta,
            "scale_inputs": self.scale_inputs,
            "winner_by_prediction": self.winner_by_prediction,
            "score_by_prediction": self.score_by_prediction,
            "zero_init_offsets": self.zero_init_offsets,
            "anchor": self.anchor,
            "speed_floor": list(self.speed_floor),
        }

    @classmethod
    def from_dict(cls, d: dict) -> RTMCTConfig:
        """Inverse of ``to_dict``; a missing, unknown, mistyped or out-of-range field is a ValueError naming it (the
        sizes are bounded, so a corrupt file cannot ask for a model of terabytes)."""
        if not isinstance(d, dict):
            raise ValueError(f"RTMCT config: expected a dict, got {type(d).__name__}")
        names = {f.name: f for f in fields(cls)}
        unknown = sorted(str(k) for k in set(d) - set(names))
        if unknown:
            raise ValueError(f"RTMCT config: unknown field {unknown[0]!r}")
        missing = [n for n, f in names.items() if f.default is MISSING and n not in d]
        if missing:
            raise ValueError(f"RTMCT config: missing field {missing[0]!r}")
        for key, value in d.items():
            _check_field(key, names[key].type, value)
        if d.get("d_model", cls.d_model) % d.get("num_heads", cls.num_heads):
            raise ValueError(f"RTMCT config: d_model {d.get('d_model')} is not a multiple of num_heads")
        d = dict(d)
        d["classes"] = tuple(ObjectClass(c) for c in d["classes"])
        d["radii"] = tuple(d["radii"])
        d["speed_scale"] = tuple(d["speed_scale"])
        d["speed_floor"] = tuple(d.get("speed_floor", ()))
        return cls(**d)


P, C, Y = ObjectClass.PEDESTRIAN, ObjectClass.CAR, ObjectClass.CYCLIST

# The paper's CODa set-up: 16 observed / 24 predicted frames at 10 Hz, three classes.
CODA = RTMCTConfig(
    name="coda",
    obs_len=16,
    pred_len=24,
    dt=0.1,
    classes=(P, C, Y),
    radii=(2.0, 5.0, 3.0),
    robot_radius=2.0,
    speed_scale=(0.1, 0.6, 0.3),
)

# The wheelchair deployment: 8 / 12 frames at 10 Hz, pedestrians and cyclists.
WHEELCHAIR = RTMCTConfig(
    name="wheelchair",
    obs_len=8,
    pred_len=12,
    dt=0.1,
    classes=(P, Y),
    radii=(2.0, 3.0),
    robot_radius=2.0,
    speed_scale=(0.2, 0.6),
)

# ETH/UCY (Social-GAN protocol): 8 / 12 frames at 2.5 Hz, pedestrians only. Speed scale: the CODa pedestrian scale
# (0.1 m per 0.1 s frame = 1 m/s at speed factor 1) expressed per 0.4 s step, 0.4 m, so the speed factors
# 0 / 0.5 / 1 / 2 span 0 to 2 m/s, which covers walking pedestrians (median ~1.2 m/s in these scenes).
ETH_UCY = RTMCTConfig(
    name="eth_ucy",
    obs_len=8,
    pred_len=12,
    dt=0.4,
    classes=(P,),
    radii=(2.0,),
    robot_radius=2.0,
    speed_scale=(0.4,),
)

# The simulator: the wheelchair horizon (8 / 12 at 10 Hz) with all three simulated classes, radii as in CODa. Speed
# scales from the motion capability of the simulated classes: about half the fastest scenario speed (cyclists 5.5 m/s,
# cars 8 m/s), so the fastest references (speed factor 2) reach it: 0.3 and 0.4 m per frame; pedestrians keep the
# CODa 0.1 m (1 m/s; social forces push them above their preferred 1.0-1.5 m/s). With a mean-speed scale (0.2 m for
# cyclists) a cyclist at 4.2 m/s lay beyond every reference and was predicted ~1 m off. The references are anchored to
# each agent's own speed and heading (``anchor``; the class scales then only scale the speed input), floored at
# 0.3 / 1 / 1 m/s: with the fixed class scales pedestrians were predicted only 12 % better than constant velocity
# (centimetre errors, docs/prediction.md). Under a fifth of the paper's width with one head (d_model 24, FFN 48): the
# paper's 4.3 ms was measured on a GPU; on the CPU the d_model-128 decoder over 50 agents x 49 modes is ~1.6 GFLOP per
# frame (see `simval bench predictor`). Agents here move centimetres per frame, so the reciprocal inputs are clipped
# and the SmoothL1 turns linear at 2 cm (with 0.1 m, d_model 32 / 2 heads: pedestrians 25.7 % below constant velocity
# on validation instead of 27.4 %).
SIM = RTMCTConfig(
    name="sim",
    obs_len=8,
    pred_len=12,
    dt=0.1,
    classes=(P, C, Y),
    radii=(2.0, 5.0, 3.0),
    robot_radius=2.0,
    speed_scale=(0.1, 0.4, 0.3),
    d_model=24,
    num_heads=1,
    ffn_dim=48,
    reciprocal_max=10.0,
    smooth_l1_beta=0.02,
    anchor=True,
    speed_floor=(0.03, 0.1, 0.1),
)

CONFIGS: tuple[RTMCTConfig, ...] = (CODA, WHEELCHAIR, ETH_UCY, SIM)
