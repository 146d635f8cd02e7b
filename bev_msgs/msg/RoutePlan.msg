# A planned route for the arrival estimate (arrival_node, topic route_plan, latched: reliable +
# transient-local depth 1, so the node gets the plan whenever it starts).  A new plan replaces
# the old one.  The same plan as CSV: `bev route` (core/route.py: read_plan_csv / write_plan_csv).
#
# Progress along the plan is the distance driven (drive_sample speed integrated) since its start:
# the start is where the car was at the header stamp (ORIGIN_AT_STAMP), or a given distance driven
# since the start of the drive (ORIGIN_DISTANCE: e.g. a plan of the whole trip sent late).

std_msgs/Header header            # stamp: when the plan starts (ORIGIN_AT_STAMP); 0 = when received

string plan_id                    # free text shown in the estimates (e.g. the destination)

RouteSegment[] segments           # the route in driving order (at most 40000)

uint8 ORIGIN_AT_STAMP = 0         # the first segment starts where the car is at header.stamp
uint8 ORIGIN_DISTANCE = 1         # ... at start_distance_m driven since the start of the drive
uint8 origin
float64 start_distance_m          # [m], >= 0 (ORIGIN_DISTANCE only)

float64 stop_duration_s           # expected wait per stop [s]; < 0 = the estimator's default
#                                   (the mean wait of the TUM fit trips' stops)

uint8 AUX_AS_NOW = 0              # the aux draw ahead is what the car draws now (HVAC relaxing
#                                   towards the ambient temperature's steady demand + LV network)
uint8 AUX_GIVEN = 1               # the aux draw ahead is aux_power_w
uint8 aux_mode
float64 aux_power_w               # auxiliary draw at the battery assumed ahead [W], >= 0 (AUX_GIVEN):
#                                   HVAC + LV network, as DriveSample.aux_power_w carries it; the
#                                   calibration's unlogged draw is added to it

float64 min_arrival_soc           # SOC to arrive with at least [1], 0..1; < 0 = the node's min_soc
