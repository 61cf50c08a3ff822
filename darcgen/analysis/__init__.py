"""What a closed-loop run is measured against and how: references, disturbances, metrics,
plant families and the Monte Carlo engine."""
