# The paper's experiment (Keith, Mansard, Miossec, Kheddar 2009, "Experiment"): a humanoid
# takes a can out of a fridge. Eleven tasks e0-e10 on the Talos upper body.
#
# World frame: the robot stands at the origin (its base link at z = 1.019 m in
# half-sitting), x points forward, y to its left, z up. Every pose is the object's world
# pose at t = 0. Units: metres, radians, seconds. docs/fridge.md describes the scene.
#
# The torso is locked with the legs. In the sequential baseline the tasks run one at a
# time, and nothing holds the right hand on the handle while the left arm works: with a
# free torso, a left-arm task turns the torso (minimum-norm solution), drags the right
# hand about 10 cm off the handle and breaks the 1 cm grasp gap. With the torso locked,
# the two arms are independent kinematic chains.
name: talos-fridge
description: >
  Talos opens a fridge with its right hand, takes a can from its shelf with its left hand,
  and closes the fridge (the paper's tasks e0-e10).
robot:
  model: talos
  locked_joints: [leg_left_1_joint, leg_left_2_joint, leg_left_3_joint, leg_left_4_joint,
                  leg_left_5_joint, leg_left_6_joint, leg_right_1_joint, leg_right_2_joint,
                  leg_right_3_joint, leg_right_4_joint, leg_right_5_joint, leg_right_6_joint,
                  torso_1_joint, torso_2_joint]
  # Half-sitting, the right arm raised toward the fridge (shoulder turned inward and
  # lifted sideways, elbow bent); both grippers closed, 0.05 rad from their stop.
  initial: {arm_right_1_joint: 0.3, arm_right_2_joint: -0.4, arm_right_4_joint: -1.0,
            gripper_right_joint: -0.05, gripper_left_joint: -0.05}
dt: 0.005
# Smooth task transitions (issue 13): every task ramps in over 0.3 s after its entry and
# out over 0.3 s after its removal (the continuous inverse, docs/mission-format.md), so
# the joint velocity never steps; `transition: 0` is the paper's hard switch.
transition: 0.3

objects:
  # -- fridge body: open at the front (x = 0.60), 0.40 deep, 0.46 wide, 0.60 high --------
  - name: fridge_back                # the root: every other part of the body is its child
    shape: {box: [0.02, 0.46, 0.6]}
    pose: {position: [0.99, 0.08, 1.0]}
    color: [0.86, 0.88, 0.91, 1.0]
  - name: fridge_left
    parent: fridge_back
    shape: {box: [0.38, 0.02, 0.6]}
    pose: {position: [0.79, 0.3, 1.0]}
    color: [0.86, 0.88, 0.91, 1.0]
  - name: fridge_right
    parent: fridge_back
    shape: {box: [0.38, 0.02, 0.6]}
    pose: {position: [0.79, -0.14, 1.0]}
    color: [0.86, 0.88, 0.91, 1.0]
  - name: fridge_top
    parent: fridge_back
    shape: {box: [0.38, 0.42, 0.02]}
    pose: {position: [0.79, 0.08, 1.29]}
    color: [0.86, 0.88, 0.91, 1.0]
  - name: fridge_bottom
    parent: fridge_back
    shape: {box: [0.38, 0.42, 0.02]}
    pose: {position: [0.79, 0.08, 0.71]}
    color: [0.86, 0.88, 0.91, 1.0]
  - name: shelf                      # top face at z = 0.90
    parent: fridge_back
    shape: {box: [0.38, 0.42, 0.015]}
    pose: {position: [0.79, 0.08, 0.8925]}
    color: [0.72, 0.84, 0.95, 1.0]
  - name: cabinet                    # what the fridge stands on (the arms never go there)
    parent: fridge_back
    shape: {box: [0.4, 0.46, 0.7]}
    pose: {position: [0.8, 0.08, 0.35]}
    color: [0.55, 0.40, 0.25, 1.0]
  # -- door: 0.03 thick, in front of the opening, hinged on its outer right edge ----------
  # Opening turns it about +z (counter-clockwise seen from above): the free edge swings
  # toward the robot's right. Beyond about 1.4 rad it would reach the robot's base.
  - name: door
    shape: {box: [0.03, 0.46, 0.6]}
    pose: {position: [0.585, 0.08, 1.0]}
    hinge: {axis: [0, 0, 1], point: [0.57, -0.15, 1.0], range: [-0.01, 1.4]}
    attach: {frame: gripper_right_base_link, from: close_right_gripper.regulated, until: end}
    color: [0.80, 0.82, 0.86, 1.0]
  - name: handle                     # vertical bar 8.5 cm in front of the door, 0.21 m from the hinge
    parent: door
    shape: {cylinder: [0.012, 0.22]}
    pose: {position: [0.485, 0.06, 0.95]}
    frames:
      # Grasp frame on the bar's axis, oriented as the right gripper holds it: the
      # fingers (gripper -z) point 30 deg to the left of +x and 25 deg down, and close
      # across the bar (gripper y horizontal).
      grasp: {position: [0, 0, 0], rpy: [0.0, 1.134464, -2.617994]}
    color: [0.30, 0.30, 0.32, 1.0]
  - name: handle_post_top            # the bar's two posts, fixed on the door
    parent: door
    shape: {box: [0.085, 0.02, 0.02]}
    pose: {position: [0.5275, 0.06, 1.05]}
    color: [0.30, 0.30, 0.32, 1.0]
  - name: handle_post_bottom
    parent: door
    shape: {box: [0.085, 0.02, 0.02]}
    pose: {position: [0.5275, 0.06, 0.85]}
    color: [0.30, 0.30, 0.32, 1.0]
  # -- the can on the shelf, 5 cm behind the opening ---------------------------------------
  - name: can
    shape: {cylinder: [0.033, 0.12]}
    pose: {position: [0.65, 0.08, 0.96]}
    frames:
      # Grasp frame on the can's axis, 2 cm above its centre, oriented as the left gripper
      # holds it: fingers pointing 35 deg to the right of +x and 20 deg down.
      grasp: {position: [0, 0, 0.02], rpy: [0.0, -1.22173, -0.610865]}
    attach: {frame: gripper_left_base_link, from: close_left_gripper.regulated, until: end}
    mass: 0.35                       # a full 33 cl can [kg]; a solid cylinder's inertia
    color: [0.80, 0.10, 0.10, 1.0]

# Tasks in the paper's order e0-e10; `priority` sets the stack order (0 = highest).
# Grippers act on their own joint and come first; then the hinge tasks, which hold the
# hand on the handle while they turn the door; then the reaching tasks. The frame tasks
# put gripper_*_base_link 12 cm behind the grasp frame along the fingers (the fingertips
# close around the grasp point).
tasks:
  - name: open_right_gripper         # e0
    type: joints
    joints: [gripper_right_joint]
    target: [-0.9]
    priority: 1
    tolerance: 0.01
    gain: {lambda_i: 0.8, lambda_f: 2.0, beta: 10.0}
    group: grippers
  - name: reach_handle               # e1 move the right arm to the fridge's handle
    type: pose
    frame: gripper_right_base_link
    target: {frame: handle.grasp, offset: {position: [0, 0, 0.12]}}
    priority: 6
    tolerance: 0.005
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 30.0}
    group: right arm
  - name: close_right_gripper        # e2 (the hand holds the door from its regulation on)
    type: joints
    joints: [gripper_right_joint]
    target: [-0.05]
    priority: 0
    tolerance: 0.01
    gain: {lambda_i: 0.8, lambda_f: 2.0, beta: 10.0}
    group: grippers
  - name: open_fridge                # e3 door to 1.2 rad (69 deg)
    type: hinge
    object: door
    target: 1.2
    priority: 4
    tolerance: 0.01
    gain: {lambda_i: 0.4, lambda_f: 2.0, beta: 20.0}
    group: right arm
  - name: close_fridge               # e4
    type: hinge
    object: door
    target: 0.0
    priority: 5
    tolerance: 0.01
    gain: {lambda_i: 0.4, lambda_f: 2.0, beta: 20.0}
    group: right arm
  - name: open_left_gripper          # e5
    type: joints
    joints: [gripper_left_joint]
    target: [-0.9]
    priority: 2
    tolerance: 0.01
    gain: {lambda_i: 0.8, lambda_f: 2.0, beta: 10.0}
    group: grippers
  - name: approach_can               # e6 left gripper into the fridge area: 12 cm before the grasp
    type: pose
    frame: gripper_left_base_link
    target: {frame: can.grasp, offset: {position: [0, 0, 0.24]}}
    priority: 10
    optional: true
    tolerance: 0.02
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 10.0}
    group: left arm
  - name: reach_can                  # e7 left gripper to the can
    type: pose
    frame: gripper_left_base_link
    target: {frame: can.grasp, offset: {position: [0, 0, 0.12]}}
    priority: 7
    tolerance: 0.005
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 30.0}
    group: left arm
  - name: close_left_gripper         # e8 (the hand holds the can from its regulation on)
    type: joints
    joints: [gripper_left_joint]
    target: [-0.3]
    priority: 3
    tolerance: 0.01
    gain: {lambda_i: 0.8, lambda_f: 2.0, beta: 10.0}
    group: grippers
  - name: lift_can                   # e9 can 5 cm up, kept upright
    type: pose
    frame: can
    target: {position: [0.65, 0.08, 1.01], rpy: [0, 0, 0]}
    priority: 8
    tolerance: 0.005
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 30.0}
    group: left arm
  - name: take_can_out               # e10 can out of the fridge, to the robot's left, upright
    type: pose
    frame: can
    target: {position: [0.38, 0.38, 1.07], rpy: [0, 0, 0]}
    priority: 9
    optional: true
    tolerance: 0.02
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 10.0}
    group: left arm

# The sequence is centred on the fridge: grasping the can makes no sense while it is
# closed. No relation keeps the left arm clear of the door: the collision constraints do.
relations:
  - {before: open_right_gripper, after: reach_handle, type: regulated-begin}
  - {before: reach_handle, after: close_right_gripper, type: regulated-begin}
  - {before: close_right_gripper, after: open_fridge, type: regulated-begin}
  - {before: open_fridge, after: open_left_gripper, type: begin-begin}
  - {before: open_fridge, after: approach_can, type: begin-begin}
  - {before: approach_can, after: reach_can, type: end-begin}
  - {before: open_left_gripper, after: reach_can, type: regulated-begin}
  - {before: reach_can, after: close_left_gripper, type: regulated-begin}
  - {before: open_fridge, after: close_left_gripper, type: regulated-begin}
  - {before: close_left_gripper, after: lift_can, type: regulated-begin}
  - {before: lift_can, after: take_can_out, type: regulated-begin}
  - {before: take_can_out, after: close_fridge, type: begin-begin}
  - {before: open_fridge, after: close_fridge, type: end-begin}

constraints:
  joint_limits: true
  velocity_limits: true              # 100 % of the URDF velocity limits
  grasp_gap: 0.01                    # the right hand stays within 1 cm of the handle
  # Dynamics (issue 13), possible with the smooth transitions above (with hard switches
  # the baseline itself reaches 368 rad/s² and 4.7x the URDF effort, docs/fridge.md).
  acceleration_limits: 10.0          # [rad/s²], every free joint
  # 80 % of the URDF effort limits. The can stands 5 cm behind the opening: 8 cm behind,
  # gravity alone loaded the left shoulder (arm_left_2_joint) to 82 % of its effort while
  # the arm reached in, whatever the schedule; 5 cm behind, 71 % (docs/fridge.md).
  torque_limits: 0.8
  collisions:
    - robot: [arm_left_4_link, arm_left_5_link, arm_left_6_link, arm_left_7_link,
              wrist_left_ft_link, gripper_left_base_link, gripper_left_motor_double_link,
              gripper_left_motor_single_link, gripper_left_inner_double_link,
              gripper_left_inner_single_link, gripper_left_fingertip_1_link,
              gripper_left_fingertip_2_link, gripper_left_fingertip_3_link]
      object: [door, fridge_left, fridge_right, fridge_top, fridge_bottom, shelf, fridge_back]
      margin: 0.01
    - robot: [arm_right_3_link, arm_right_4_link, arm_right_5_link, arm_right_6_link,
              arm_right_7_link, wrist_right_ft_link, gripper_right_base_link,
              gripper_right_motor_double_link, gripper_right_motor_single_link,
              gripper_right_inner_double_link, gripper_right_inner_single_link,
              gripper_right_fingertip_1_link, gripper_right_fingertip_2_link,
              gripper_right_fingertip_3_link]
      object: [door, fridge_left, fridge_right, fridge_top, fridge_bottom, shelf, fridge_back]
      margin: 0.01
    - robot: [base_link, torso_2_link]
      object: door
      margin: 0.01
    # Self-collision (11c, the paper evaluates "both collision with the environment and
    # self-collision of the robot"): each arm against the (locked) torso, and the arms
    # against each other. Pairs the SRDF disables or that one URDF joint joins (the
    # shoulders on the torso) are left out. In half-sitting the upper arms hang 2.0-2.2 cm
    # from the torso hulls; the hands stay more than 21 cm apart.
    - robot: &left_arm [arm_left_3_link, arm_left_4_link, arm_left_5_link, arm_left_6_link,
                        arm_left_7_link, wrist_left_ft_link, gripper_left_base_link,
                        gripper_left_motor_double_link, gripper_left_motor_single_link,
                        gripper_left_inner_double_link, gripper_left_inner_single_link,
                        gripper_left_fingertip_1_link, gripper_left_fingertip_2_link,
                        gripper_left_fingertip_3_link]
      robot_other: &torso [torso_1_link, torso_2_link, base_link]
      margin: 0.01
    - robot: &right_arm [arm_right_3_link, arm_right_4_link, arm_right_5_link,
                         arm_right_6_link, arm_right_7_link, wrist_right_ft_link,
                         gripper_right_base_link, gripper_right_motor_double_link,
                         gripper_right_motor_single_link, gripper_right_inner_double_link,
                         gripper_right_inner_single_link, gripper_right_fingertip_1_link,
                         gripper_right_fingertip_2_link, gripper_right_fingertip_3_link]
      robot_other: *torso
      margin: 0.01
    - robot: *left_arm
      robot_other: *right_arm
      margin: 0.05
