"""Reports and pictures: check, compare, sweeps, mesh convergence, Campbell
diagrams, plots and rendering."""
