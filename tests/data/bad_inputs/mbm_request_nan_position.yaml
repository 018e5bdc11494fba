start_state:
  joint_state:
    name: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
    position: [0, .nan, 0, 0, 0, 0]
group_name: manipulator
goal_constraints:
  - joint_constraints:
      - joint_name: shoulder_pan_joint
        position: 0.5
      - joint_name: shoulder_lift_joint
        position: -1.2
      - joint_name: elbow_joint
        position: 0.3
      - joint_name: wrist_1_joint
        position: -1.57
      - joint_name: wrist_2_joint
        position: 0
      - joint_name: wrist_3_joint
        position: 0
