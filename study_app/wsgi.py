"""The app for a WSGI server run from the shell, configured by environment variables:

    EMOSTUDY_PROTOCOL=protocols/mm23.yaml EMOSTUDY_STIMULI=stimuli/ \\
    EMOSTUDY_DATABASE_URL=postgresql+psycopg://... gunicorn -w 4 study_app.wsgi:app
"""

from __future__ import annotations

import os

from study_app.app import create_app
from study_app.server import freeze_startup_objects

app = create_app(
    os.environ["EMOSTUDY_PROTOCOL"],
    os.environ.get("EMOSTUDY_STIMULI"),
    seed=int(os.environ.get("EMOSTUDY_SEED", "0")),
)
freeze_startup_objects()
