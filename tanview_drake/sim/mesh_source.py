"""Where a scenario's mesh object comes from: a path, package://PKG/PATH (Drake's package map) or
pybullet_data://PATH (inside the installed pybullet package). Apart from `objects` so that the
scenario's own checks can resolve a mesh without loading what builds it."""

from __future__ import annotations

import sys
from pathlib import Path

from .files import why_missing

__all__ = ["MESH_SUFFIXES", "PYBULLET_HINT", "MeshSourceError", "resolve_mesh"]

# The mesh files trimesh reads here, and the renderer and Meshcat after smoothing (as OBJ).
MESH_SUFFIXES = (".obj", ".stl", ".ply")
PYBULLET_HINT = (
    "pip install 'tanview_drake[objects]' (the pybullet package; its registry here has a wheel "
    f"for Python 3.11 only, this is Python {sys.version_info.major}.{sys.version_info.minor}"
)


class MeshSourceError(ValueError):
    """A mesh file that cannot be found or read; one line saying what to do."""


def resolve_mesh(uri: str) -> Path:
    """The file a scenario's `end_effector.object.mesh` names: a path, package://PKG/PATH
    (Drake's package map) or pybullet_data://PATH (inside the installed pybullet package)."""

    if uri.startswith("pybullet_data://"):
        try:
            import pybullet_data
        except ImportError:
            raise MeshSourceError(
                f"{uri} needs the pybullet package, which is not installed: {PYBULLET_HINT}; "
                "on other versions it builds from source or fails)"
            ) from None
        path = Path(pybullet_data.getDataPath()) / uri[len("pybullet_data://") :]
    elif uri.startswith("package://"):
        from pydrake.multibody.parsing import PackageMap

        try:
            path = Path(PackageMap().ResolveUrl(uri))
        except Exception as exc:  # noqa: BLE001 -- pydrake raises RuntimeError with long text
            raise MeshSourceError(f"cannot resolve {uri}: {' '.join(str(exc).split())}") from None
    elif "://" in uri:
        # Path() would collapse the scheme's "//" and report "not found: http:/...": name what it is.
        scheme = uri.split("://", 1)[0]
        raise MeshSourceError(
            f"{uri}: {scheme}:// is not a mesh source this package reads (a path, package:// or "
            "pybullet_data://); download the file and give its path"
        )
    else:
        path = Path(uri).expanduser()
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshSourceError(f"{uri} is not a mesh file ({', '.join(MESH_SUFFIXES)})")
    if not path.is_file():
        missing = why_missing(path)
        if missing is None:
            raise MeshSourceError(f"mesh {path} is not a file (a directory?)")
        if missing != "not found":
            raise MeshSourceError(f"mesh {path} is {missing}")
        where = (
            ""
            if path.is_absolute()
            else f" (a relative path is from the working directory, {Path.cwd()}, or the scenario file's folder)"
        )
        raise MeshSourceError(f"mesh file not found: {path}{where}")
    return path
