# Off-screen sensors of the twin (OSMesa): 2D MT images, 3D depth and intensity; VTK export.
# Sources are added as they land.
