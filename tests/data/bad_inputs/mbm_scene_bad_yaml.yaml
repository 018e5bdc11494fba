world: {collision_objects: [
