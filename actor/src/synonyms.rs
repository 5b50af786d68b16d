//! Other names a category is trained under (`[episodes] synonyms = true`): each training
//! episode searches for its category by a name drawn from its own and these, so that the
//! planner learns a neighbourhood of the text space around each category rather than one
//! point of it — what searching by a name never trained on relies on. Synonyms and short
//! descriptions by context; every name is in the embedded table, so actors need no model.
//! The names the zero-shot experiment evaluates ("boat", "airplane", "truck", "oil tank",
//! "a large cargo ship") are kept out, so that they stay unseen.

use std::collections::HashMap;

use diffvas_common::{
    Category,
    text::{TargetEncoder, TextError},
};
use rand::Rng;

/// Per world category, the names besides its own that training may search for it by.
pub const SYNONYMS: &[(&str, &[&str])] = &[
    ("ship", &["vessel", "maritime vessel", "ferry", "a vessel on the sea"]),
    ("harbor", &["port", "dock", "pier", "marina", "a pier on the waterfront"]),
    ("plane", &["aircraft", "jet", "airliner", "an aircraft on the apron"]),
    ("helicopter", &["chopper", "a helicopter on a helipad"]),
    ("large-vehicle", &["lorry", "bus", "trailer", "a lorry on the road"]),
    ("small-vehicle", &["car", "small car", "passenger car", "a car in a parking lot"]),
    ("storage-tank", &["fuel tank", "tank", "silo", "a round tank at an industrial site"]),
    ("swimming-pool", &["pool", "a pool in a garden"]),
    ("tennis-court", &["court", "a tennis court in a park"]),
    ("roundabout", &["traffic circle", "a roundabout on the road"]),
    ("bridge", &["a bridge over the river"]),
];

/// The synonyms of `category` (none for a category outside the world's).
pub fn synonyms_of(category: &Category) -> &'static [&'static str] {
    SYNONYMS.iter().find(|(c, _)| Category::new(c) == *category).map_or(&[], |(_, names)| names)
}

/// Each category's synonyms' embeddings (its own name's is the caller's: the lockstep's text).
#[derive(Clone, Debug, Default)]
pub struct TargetNames {
    by_category: HashMap<Category, Vec<Vec<f32>>>,
}

impl TargetNames {
    /// Embeds every category's synonyms.
    pub fn embed<'c>(
        encoder: &TargetEncoder,
        categories: impl IntoIterator<Item = &'c Category>,
    ) -> Result<Self, TextError> {
        let by_category = categories
            .into_iter()
            .map(|c| Ok((c.clone(), synonyms_of(c).iter().map(|n| encoder.embed(n)).collect::<Result<_, _>>()?)))
            .collect::<Result<_, TextError>>()?;
        Ok(TargetNames { by_category })
    }

    /// Given synonym embeddings (tests with small text widths).
    #[cfg(test)]
    pub(crate) fn from_embeddings(by_category: impl IntoIterator<Item = (Category, Vec<Vec<f32>>)>) -> Self {
        TargetNames { by_category: by_category.into_iter().collect() }
    }

    /// Draws one of `category`'s names uniformly, its own among them: a synonym's embedding,
    /// or `None` for its own name (always, for a category without synonyms).
    pub fn draw(&self, category: &Category, rng: &mut impl Rng) -> Option<&[f32]> {
        let synonyms = self.by_category.get(category)?;
        let k = rng.random_range(0..=synonyms.len());
        synonyms.get(k).map(Vec::as_slice)
    }
}

#[cfg(test)]
mod tests {
    use diffvas_common::category::WORLD_CATEGORIES;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn every_world_category_has_synonyms_the_table_embeds() {
        let names = TargetNames::embed(
            &TargetEncoder::table_only(),
            &WORLD_CATEGORIES.iter().map(|c| Category::new(c)).collect::<Vec<_>>(),
        )
        .expect("every synonym is in the embedded table");
        for c in WORLD_CATEGORIES {
            assert!(!names.by_category[&Category::new(c)].is_empty(), "{c} has no synonym");
        }
    }

    #[test]
    fn draws_cover_the_own_name_and_every_synonym() {
        let enc = TargetEncoder::table_only();
        let ship = Category::new("ship");
        let names = TargetNames::embed(&enc, [&ship]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut seen = std::collections::HashSet::new();
        let mut own = 0;
        for _ in 0..200 {
            match names.draw(&ship, &mut rng) {
                Some(v) => _ = seen.insert(v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()),
                None => own += 1,
            }
        }
        assert_eq!(seen.len(), synonyms_of(&ship).len(), "every synonym drawn");
        // Five names, uniformly: the own name about 40 times in 200.
        assert!((20..=60).contains(&own), "own name drawn {own} times");
        assert!(!seen.contains(&enc.embed("ship").unwrap().iter().map(|x| x.to_bits()).collect::<Vec<_>>()));
        assert!(names.draw(&Category::new("plane"), &mut rng).is_none());
    }
}
