"""``python -m services.sim``: the MuJoCo lab as a bus service (``services/sim/service.py``).

    AUTOCHEM_SIM_RTF=max AUTOCHEM_SIM_SEED=3 python -m services.sim
"""

from __future__ import annotations

import sys

from services.sim.service import main

if __name__ == "__main__":
    sys.exit(main())
