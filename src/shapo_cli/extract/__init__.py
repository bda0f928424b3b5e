"""Surface extraction from implicit fields: coarse-to-fine marching cubes, mesh files, turntable renders."""
