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
    Raw and adapted CIEDE2000 and hue error of a look; scoring over views against the mesh.
gamut
    Oklab, and bringing wanted colours into what a layer can show (hue and lightness kept).
correct, choose
    The look correction, and the per-stack choice of its compression by measurement.
refine
    Refinement of the printed colours over views across the cone.
stack_look
    A stack folder's layers on the grid the look is computed on; the tile's medium and cone.
"""
