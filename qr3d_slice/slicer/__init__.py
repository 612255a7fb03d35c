"""Direct slicing of B-spline solids and toolpath generation."""
