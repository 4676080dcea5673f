"""Fault reactions, above the per-tick core: the plan of a failure (Crocoddyl), rollouts
that choose between it and the QP alone, and the sources that hand the choice to the core
(inline, logged, or a worker process)."""
