"""Free-path trajectory optimisation: problem statement, transcription, refinement."""

from .plan import PlannedTrajectory, PlanOptions, PlanStats, TrajectoryProblem, plan_trajectory

__all__ = ["PlanOptions", "PlanStats", "PlannedTrajectory", "TrajectoryProblem", "plan_trajectory"]
