name: ok
fixed_frame_transforms:
  - child_frame_id: world
    transform:
      rotation: [0, 0, 0, 1]
      translation: [0, 0, 0]
world:
  collision_objects:
    - id: Box1
      primitives:
        - type: cone
          dimensions: [0.2, 0.3, 0.4]
      primitive_poses:
        - position: [0.6, 0.0, 0.3]
          orientation: [0, 0, 0, 1]
