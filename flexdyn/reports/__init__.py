"""Reports and pictures: check, compare, sweeps, mesh convergence, Campbell
diagrams, plots, fields and rendering."""
