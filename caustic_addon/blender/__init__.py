"""The Blender side: a Blender scene to plain arrays, and results back into Blender.

Data flows one way: ``bpy`` data -> :mod:`caustic_addon.core` arrays -> GPU passes or the numpy
bake (chosen once, in :mod:`caustic_addon.bake`) -> float images -> Blender images, EXR files,
material nodes and attributes. ``ui/`` (properties, operators, panels, handlers) and the command
line call these modules; nothing here imports ``ui/``. Importing this package needs only numpy:
each module imports ``bpy`` inside the functions that read or write Blender data.

- :mod:`.extract`: glass, lights and receivers read into a ``CausticScene``; roles by name or
  selection; the computation's call and its one-line summary.
- :mod:`.caustic_bake`: the caustic bake of a Blender scene (roles and settings on ``scene.caustic``,
  the image, the EXR, the receiver's material, frame ranges).
- :mod:`.mesh_curvature`, :mod:`.uv_curvature`: curvature into point attributes, into UV images.
- :mod:`.imageio`: float images to Blender images, EXR (OpenEXR) and PNG previews.
- :mod:`.live_preview`: the viewport preview's engine (state, change tracking, passes, drawing).
- :mod:`.files`: opening and saving .blend files (command line, demo).
- :mod:`.samples`, :mod:`.sample_scenes`: the sample scenes; :mod:`.demo`: the main job.
"""
