"""Hierarchical torque control for physical human-robot interaction (pHRI).

The control core (tasks, constraints, solvers, the per-cycle model snapshot) lives in this
package and contains no bus code; the cell processes wrap it.
"""

__version__ = "0.1.0"
