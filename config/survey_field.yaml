# A survey over the bundled DEM (tfnmpc survey; core/survey.py): a 1.2 km x 0.75 km field in the valley
# north of the default path (about 35 m of relief), 7 east-west legs 100 m apart, flown at h_c = 30 m
# with h_min = 10 m, each with a 100 m lead-in.
survey:
  area:
    rectangle: {center: [-84.1700, 36.6110], width_m: 750.0, length_m: 1200.0}
  coordinates: lonlat
  line_heading_deg: 90.0
  line_spacing_m: 100.0
  clearance_m: 30.0
  min_clearance_m: 10.0
  speed_mps: 25.0
  turn: climb_and_hold
  lead_in_m: 100.0
