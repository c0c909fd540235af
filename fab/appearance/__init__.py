"""What a viewer sees: the stack through its medium, lit by the room (DESIGN 4.8), and the colour
corrections made on that model.

Modules
-------
cone
    Directions of the room light inside the medium (the critical cone, cosine-weighted).
lit
    The lit fraction of every layer, fast (sheared running product on a working grid), with the
    inter-reflection fill measured against a path tracer.
lit_reference
    The same integral by brute force, pixel by pixel: the reference the fast model is checked on.
look
    The look of a stack from one view: attenuation and airlight along the slanted path, front to
    back over a background.
judge, score
    CIEDE2000 of a look raw, after a gain and offset and after a gain alone, with what the
    adaptations forgive (contrast kept, SSIM of lightness) and the hue error; scoring over views
    against the mesh.
gamut
    Oklab, and bringing wanted colours into what a layer can show (hue and lightness kept).
visible
    The front-most printed pixel along every ray of a view, and where layers meet.
targets, reference
    Depth-graded targets: the reference look each stack is built on (fitted for a path of
    contrast levels) and the aerial perspective of deeper layers, one JND per layer boundary.
correct, choose
    The look correction to per-layer targets, and the per-stack choice by the judge (and of the
    one-target correction's compression).
refine
    Refinement of the printed colours over views across the cone.
stack_look
    A stack folder's layers on the grid the look is computed on; the tile's medium and cone.
"""
