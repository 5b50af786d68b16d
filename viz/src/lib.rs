//! Pictures for people to look at: scenes, episodes and searches step by step (`scene`), and
//! charts of results (`plot`), drawn with plotters in one embedded typeface (`font`).

mod font;
mod lettering;
pub mod plot;
pub mod scene;
