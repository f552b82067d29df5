"""`ccik view`: a live 3-D view of a robot in the browser (needs the optional extra ccik[view], viser).

`Viewer(model)` serves the view and returns at once; `show(q)`, `target`, `play(result)` and
`close()` drive it from the caller's own loop. `ccik view` (ccik/cli/view.py) is the command.
Importing this package does not import viser; starting a Viewer does.
"""

from .run_file import Obstacle, Run, load_run, run_from_result, write_run
from .server import ViewError
from .viewer import Viewer

__all__ = ["Viewer", "ViewError", "Run", "Obstacle", "load_run", "write_run", "run_from_result"]
