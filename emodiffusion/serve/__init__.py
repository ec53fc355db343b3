"""The local web viewer: ``emodiffusion view`` serves a page that plays an animation on a 3D head
in sync with its audio (see docs/viewer.md).

    from emodiffusion.serve import ViewerHTTPServer, ViewerSession
    server = ViewerHTTPServer(ViewerSession.from_paths("take.json", audio="take.wav"), port=0)
    server.start_background(); print(server.url); ...; server.close()
"""

from emodiffusion.serve.inputs import ServedFile, ViewerInputError, load_animation, load_audio
from emodiffusion.serve.viewer import ViewerHTTPServer, ViewerSession, ViewerSetupError, check_static_files

__all__ = ["ServedFile", "ViewerHTTPServer", "ViewerInputError", "ViewerSession", "ViewerSetupError",
           "check_static_files", "load_animation", "load_audio"]
