"""The synthetic driving world: procedural streets, a JAX ray caster, noisy semantics,
snippet datasets and export to KITTI's layouts."""
