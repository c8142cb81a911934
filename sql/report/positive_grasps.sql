-- The positive ground-truth rectangles the report draws on its image grids (the dataset
-- card's samples, the prediction overlays).
--
-- Inputs: `grasps`. Output: one row per positive rectangle (success), in the order scene_id,
-- grasp_index. DISTINCT: a grasp row that several stages publish is drawn once. The report
-- keeps the scenes of a grid: `WHERE scene_id IN (…) ORDER BY scene_id, grasp_index` around
-- this query.
SELECT DISTINCT scene_id, grasp_index, x_px, y_px, width_px, jaw_px, theta_rad
FROM grasps
WHERE success
ORDER BY scene_id, grasp_index
