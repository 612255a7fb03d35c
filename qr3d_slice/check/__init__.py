"""`qr3d check`: render the code as a camera above it sees it, and decode it.

* `scene`: what is looked at: the code's height field in its frame, from
  the surface patches or from printed roads;
* `embedded`: scenes of an embedding, or of an embedded part's record;
* `camera`: the ambient-occlusion camera, materials, per-module statistics;
* `decode`: OpenCV's QR detectors on the picture, and the verdict.

The command is `qr3d_slice.commands.check`.
"""
