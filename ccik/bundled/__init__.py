"""The bundled data: the problem files of problems/ in the repository (robots, the paper's
configurations, IK sets, trajectories, calibration data) in `data`, and how a name or a path is
resolved to one of them."""

from __future__ import annotations

from pathlib import Path

# In the repository ccik/bundled/data is a link to problems/; in an installed wheel it is a copy.
PROBLEMS_DIR = (Path(__file__).parent / "data").resolve()


def bundled_names(folder: Path) -> list[str]:
    """Stems of the TOML files in a problems folder."""
    return sorted(p.stem for p in folder.glob("*.toml"))


def resolve(name_or_path: str | Path, folder: Path, what: str, plural: str | None = None) -> Path:
    """A path as given, or the bundled `folder/NAME.toml` for a bare name; ValueError if neither."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = folder / f"{name_or_path}.toml"
        if not path.exists():
            raise ValueError(
                f"unknown {what} '{name_or_path}': not a file, and not one of the bundled {plural or what + 's'} "
                f"({', '.join(bundled_names(folder))})"
            )
    return path
