# Parameters of uam_perception/tag_detector (see tag_detector_node.py for units and ranges).
# The paper_sim tag: AprilTag 36h11 id 0.
# /**/tag_detector: this node in any namespace (a plain "tag_detector:" would apply in the root one only)
/**/tag_detector:
  ros__parameters:
    family: 'DICT_APRILTAG_36h11'
    tag_id: 0                    # -1 = the first tag found
    refine: 'edge'               # edge | none | subpix | contour | apriltag
    edge_samples: 12
    subpix_win_px: 4
    roi_margin_px: 24.0
    roi_margin_frac: 0.5
    track: true
    min_side_px: 8.0
    thresh_win_min_px: 5
    thresh_win_max_px: 15
    publish_debug_image: false
    reacquire_decimation: 2      # search after a lost track at 1/2 size, confirmed at full size
    reacquire_thresh_win_px: 3
    max_future_s: 0.5            # images stamped further ahead of the clock are dropped
    max_input_age_s: 0.5         # older images (node clock minus stamp) are skipped
    opencv_threads: 1            # cv2.setNumThreads for the process (0 = one per core)
