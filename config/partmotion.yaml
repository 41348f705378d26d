# Parameters of partmotion_node; use with: --ros-args --params-file config/partmotion.yaml
partmotion_node:
  ros__parameters:
    method: hybrid              # hybrid (learned screws + articulation fit; the default, see README) | screw-fit (classical search + fit) | model (learned alone)
    model_path: ""              # empty: the checkpoint shipped with the package
    device: cpu                 # cpu | cuda | auto
    refine_steps: 0             # method model only: fit the decoder to each pair's second frame (30 cost ~4 encodes); 0: off
    num_points: 0               # points per predicted cloud; 0: every point of the first frame
    min_pose_delta: 0.05        # joint units between the two frames of a pair
    sync_tolerance: 0.05        # seconds between a cloud and its joint state
    joint_names: [""]           # empty: all joints of the first JointState
    prismatic_joints: [""]      # joints measured in metres
    revolute_joints: [""]       # joints measured in radians (with infer_joint_types, the rest are found)
    infer_joint_types: false    # the fits find the type of a joint in neither list; false: such joints are revolute
    max_joints: 6               # most joints that may move between a pair's frames (1 to 16); more are refused
    cloud_topic: points
    joint_state_topic: joint_states
    publish_predictions: true
    viewpoint: sensor           # the cloud frame's origin is the depth sensor; unknown: every surface taken as seen
    camera: auto                # the camera may move between the frames (the static body is registered); still: one sensor frame
    max_camera_translation: 0.5 # m: a pair whose sensor moved farther is refused
    max_camera_rotation: 30.0   # degrees: a pair whose sensor turned more is refused
    target_frame: ""            # if set, clouds in other frames are dropped
    crop_min: [0.0]             # crop box corners x, y, z; one value: no crop
    crop_max: [0.0]
    max_extrapolation: 1.0      # refuse targets beyond this many |phi2 - phi1| outside the pair
    max_queries: 64             # most target poses per ~/predict request
    max_response_points: 2000000  # most points in one ~/predict answer (queries x points per cloud)
    max_points: 100000          # per input cloud; larger clouds are thinned evenly
    max_range: 20.0             # metres from the sensor; farther points are dropped and counted
    max_joint_position: 100.0   # |position| (rad or m) beyond which a joint state is refused
    pose_sigma: 0.0             # noise of the joint readings (rad or m) the fits allow for; 0: exact
    fit_time_budget: 10.0       # seconds the articulation fit may take per pair; past it, its best so far (status notes say so)
