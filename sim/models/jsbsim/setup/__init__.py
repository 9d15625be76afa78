"""``formflight aircraft setup``: any JSBSim airframe measured, tuned and verified for formflight's autopilot.

``harness`` flies one aircraft on the bench (trims, open-loop steps, closed-loop autopilot runs), ``identify``
measures it (trim sweep, stall and top speed, control signs, step responses), ``design`` turns the measurements
into limits, gains and the guidance envelope, ``verify`` flies the verification cases against stated targets,
``write`` writes autopilot.toml, the guidance snippet, the report and its figure (all or nothing).
"""

from sim.models.jsbsim.setup.harness import UntrimmableError
from sim.models.jsbsim.setup.run import SetupResult, check_existing, report_md, setup, write_setup
from sim.models.jsbsim.setup.write import FIGURE_FILE, REPORT_FILE, SNIPPET_FILE, ForeignFileError, check_writable

__all__ = ["FIGURE_FILE", "REPORT_FILE", "SNIPPET_FILE", "ForeignFileError", "SetupResult", "UntrimmableError",
           "check_existing", "check_writable", "report_md", "setup", "write_setup"]
