"""The paper's math in plain numpy: no bpy, no GL. Every GPU result is tested against it."""
