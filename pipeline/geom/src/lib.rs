//! grasp-geom
