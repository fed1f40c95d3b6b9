"""planner: trajectory optimisation and QP resolved-rate control on screwkin models."""
