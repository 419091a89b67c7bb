"""``python -m coopfmu ...`` is the ``coopfmu`` command (works without the console script on PATH)."""
from .cli import process_main

process_main()
