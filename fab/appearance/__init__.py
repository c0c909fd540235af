"""What a viewer sees: the stack through its medium, lit by the room (DESIGN 4.8).

Modules
-------
cone
    Directions of the room light inside the medium (the critical cone, cosine-weighted).
lit
    The lit fraction of every layer, fast (sheared running product on a working grid).
lit_reference
    The same integral by brute force, pixel by pixel: the reference the fast model is checked on.
"""
