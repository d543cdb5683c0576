"""Design robots for independent control: the design space and its limits
(:mod:`.space`), batch evaluation on the sweep engine (:mod:`.evaluate`), the fastest single design
(:mod:`.single`), robot-set co-design (:mod:`.coset`) and a run's outputs (:mod:`.report`)."""

from .space import DesignSpace, load_design_space

__all__ = ["DesignSpace", "load_design_space"]
