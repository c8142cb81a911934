-- Dataset card: the size of each subset of each split scheme and fold.
--
-- Inputs: `splits` and `scenes`. Output: one row per scheme, fold and subset with n_scenes
-- (distinct scene_id: a split row or scene that several stages publish counts once) and
-- n_objects (distinct object_id; object-wise schemes never share an object between subsets).
WITH s AS (
  SELECT scene_id, min(object_id) AS object_id FROM scenes GROUP BY scene_id
)
SELECT sp.scheme, sp.fold, sp.subset,
       count(DISTINCT sp.scene_id) AS n_scenes,
       count(DISTINCT s.object_id) AS n_objects
FROM splits sp JOIN s ON s.scene_id = sp.scene_id
GROUP BY sp.scheme, sp.fold, sp.subset
ORDER BY sp.scheme, sp.fold, sp.subset
