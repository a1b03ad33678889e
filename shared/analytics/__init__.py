"""What operators read off the tracks: counts per zone and line, dwell, density."""
