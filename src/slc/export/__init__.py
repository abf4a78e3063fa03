"""Scene export to other renderers: ``description`` (Mitsuba side) and ``blender`` (bpy side)."""
