-- Labelling yield of the simulated scenes, per object and grasp sampler (`trial.sampler`:
-- reference, antipodal, manual; `all` sums them): scenes, trials, successes, the success rate,
-- and the scenes with at least one success. `liftable` is false for an object whose trials,
-- over every sampler, never lifted it: no 2F-85 grasp drawn here can lift it (e.g. wider than
-- the gripper opens), so its scenes train no positive and the accuracy rule leaves them out
-- (schemas/README.md): the report lists such objects apart, not as model failures.
--
-- Inputs: `scenes` (scene_id, object_id) and `grasps` (label_source 'sim_trial', trial.sampler);
-- rows repeated across stages count once.
WITH s AS (
  SELECT DISTINCT scene_id, object_id FROM scenes
),
g AS (
  SELECT DISTINCT scene_id, grasp_index, success, trial['sampler'] AS sampler
  FROM grasps
  WHERE label_source = 'sim_trial'
),
j AS (
  SELECT s.object_id, g.scene_id, g.sampler, g.success
  FROM g JOIN s ON g.scene_id = s.scene_id
),
by_sampler AS (
  SELECT object_id, sampler,
         count(DISTINCT scene_id) AS n_scenes,
         count(*) AS n_trials,
         sum(CASE WHEN success THEN 1 ELSE 0 END) AS n_success,
         count(DISTINCT CASE WHEN success THEN scene_id END) AS n_scenes_with_success
  FROM j GROUP BY object_id, sampler
  UNION ALL
  SELECT object_id, 'all' AS sampler,
         count(DISTINCT scene_id),
         count(*),
         sum(CASE WHEN success THEN 1 ELSE 0 END),
         count(DISTINCT CASE WHEN success THEN scene_id END)
  FROM j GROUP BY object_id
),
obj AS (
  SELECT object_id, sum(CASE WHEN success THEN 1 ELSE 0 END) > 0 AS liftable
  FROM j GROUP BY object_id
)
SELECT b.object_id, b.sampler, b.n_scenes, b.n_trials, b.n_success,
       CAST(b.n_success AS DOUBLE) / b.n_trials AS success_rate,
       b.n_scenes_with_success, o.liftable
FROM by_sampler b JOIN obj o ON b.object_id = o.object_id
ORDER BY b.object_id, b.sampler
