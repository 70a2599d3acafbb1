# The example drive set: three road events of a durability schedule for the default rig's
# front-left corner, as a wheel force transducer records them (512 Hz, kN; the rig runs at
# 256 Hz in N, so every target is resampled and converted). Made by scripts/make_example_set;
# docs/driveset.md describes the events. Run it with: iterate --ros-args -p drive_set:=example
#
# Keys per target: file (relative to this file), name, order, tolerance_pct,
# channel_tolerance_pct, damage_ratio_band, peak_ratio_band, target_band_filter, sample_rate.
targets:
  - name: rough_road
    file: rough_road.rsp
    # 3.5 % of Fz_vert's RMS lies above the 50 Hz control band: band-limited, it reaches 1 %
    target_band_filter: true
    damage_ratio_band: [0.8, 1.25]
  - name: pothole
    file: pothole.rsp
    # the impacts put 0.7 % of Fz_vert's RMS above 50 Hz: band-limited, the in-band error need not
    # get below 0.7 %
    target_band_filter: true
    peak_ratio_band: [0.9, 1.1]
  - name: brake_corner
    file: brake_corner.rsp
    # its out-of-band floor is 1.4 % (Fz_vert): a 2 % tolerance is reachable without the band filter
    tolerance_pct: 2.0
