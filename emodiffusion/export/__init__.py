"""Exports of blendshape animations: ARKit / Audio2Face JSON, NumPy, Live Link Face CSV, glTF.

    from emodiffusion.export import export_animation
    export_animation(values51, 25, "take.csv")            # Live Link Face CSV at 60 fps
    export_animation(values51, 25, "face.glb")            # the built-in head, animated
    export_animation(values51, 25, "me.glb", head="my_avatar.glb")

See docs/exports.md for every format.
"""

from emodiffusion.export.files import (
    FORMATS, Animation, ExportError, ExportResult, export_animation, format_for_path, resample_linear,
    write_animation,
)
from emodiffusion.export.readers import read_animation

__all__ = ["FORMATS", "Animation", "ExportError", "ExportResult", "export_animation", "format_for_path",
           "read_animation", "resample_linear", "write_animation"]
