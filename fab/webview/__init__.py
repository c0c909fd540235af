"""The interactive 3D preview in the browser: a self-contained page with a WebGL2 viewer."""
