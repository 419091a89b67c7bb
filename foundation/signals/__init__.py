"""Signal-name tables of the scenarios' systems, shared by the FMU adapters, the SSP systems, the monolithic
references and the plots, so that a reference column and a co-simulation column of the same signal have the
same name (``component.variable``)."""
from __future__ import annotations


def column(component: str, variable: str) -> str:
    """The recorded column of ``variable`` of ``component``: ``plant_A465.q[1]``."""
    return f"{component}.{variable}"
