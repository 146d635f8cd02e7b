# One piece of a planned route (bev_msgs/RoutePlan): what a navigation system knows about it.
# The arrival estimator (core/route.py) drives it as a synthetic speed profile: a ramp from the
# speed it is entered with to a cruise speed, cruising with the typical speed fluctuations, and
# for each stop a deceleration to standstill, the wait, an acceleration back; the cruise speed is
# solved so that the segment takes length_m / speed_mps.

float64 length_m                  # length along the road [m], > 0

bool has_elevation                # true: start/end_elevation_m give the height; false: grade_rad
float64 start_elevation_m         # height at the start of the segment [m] (any datum; differences count)
float64 end_elevation_m           # height at its end [m]
float64 grade_rad                 # mean road angle [rad], + = uphill; used when has_elevation is false

float64 speed_mps                 # expected MEAN speed over the segment [m/s], > 0: its length / the
#                                   time expected on it, stops and waits included (a navigation
#                                   ETA's speed; `bev route from-trip` measures it that way)
uint32 stops                      # times the car comes to a standstill in it (lights, junctions;
#                                   not the arrival at the end of the plan) [count], 0 = none
