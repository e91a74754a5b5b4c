"""Every term of docs/method.md, each behind the :class:`Term` interface."""

from solver.terms.base import Human, Period, Term
from solver.terms.collision import CollisionAvoidance
from solver.terms.human import HumanAwareness
from solver.terms.joint_limits import JointLimits
from solver.terms.manipulability import Manipulability
from solver.terms.relaxation import Relaxation
from solver.terms.singularity import SingularityGuard
from solver.terms.ssm import SpeedSeparation
from solver.terms.tracking import Tracking

TERM_CLASSES = (
    Tracking,
    JointLimits,
    CollisionAvoidance,
    Relaxation,
    Manipulability,
    HumanAwareness,
    SingularityGuard,
    SpeedSeparation,
)

__all__ = [
    "TERM_CLASSES",
    "HumanAwareness",
    "Human",
    "JointLimits",
    "Manipulability",
    "CollisionAvoidance",
    "Period",
    "Relaxation",
    "SingularityGuard",
    "SpeedSeparation",
    "Term",
    "Tracking",
]
