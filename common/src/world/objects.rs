//! The object kinds the embedded world draws, and one placed object.

use super::terrain::Terrain;
use crate::{
    category::Category,
    geometry::{Point, oriented_box},
    scene::LabeledObject,
};

/// A drawable object class; each maps to one DOTA category.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectKind {
    /// `ship`.
    Ship,
    /// `harbor` (a pier).
    Harbor,
    /// `plane`.
    Plane,
    /// `helicopter`.
    Helicopter,
    /// `large-vehicle`.
    LargeVehicle,
    /// `small-vehicle`.
    SmallVehicle,
    /// `storage-tank`.
    StorageTank,
    /// `swimming-pool`.
    SwimmingPool,
    /// `tennis-court`.
    TennisCourt,
    /// `roundabout`.
    Roundabout,
    /// `bridge`.
    Bridge,
}

impl ObjectKind {
    /// The DOTA category name.
    pub fn category_name(self) -> &'static str {
        match self {
            ObjectKind::Ship => "ship",
            ObjectKind::Harbor => "harbor",
            ObjectKind::Plane => "plane",
            ObjectKind::Helicopter => "helicopter",
            ObjectKind::LargeVehicle => "large-vehicle",
            ObjectKind::SmallVehicle => "small-vehicle",
            ObjectKind::StorageTank => "storage-tank",
            ObjectKind::SwimmingPool => "swimming-pool",
            ObjectKind::TennisCourt => "tennis-court",
            ObjectKind::Roundabout => "roundabout",
            ObjectKind::Bridge => "bridge",
        }
    }

    /// The terrain the object's centre must lie on, for kinds that have one.
    pub fn ground(self) -> Option<Terrain> {
        match self {
            ObjectKind::Ship => Some(Terrain::Water),
            ObjectKind::Plane | ObjectKind::Helicopter => Some(Terrain::Apron),
            ObjectKind::StorageTank => Some(Terrain::Industrial),
            ObjectKind::SwimmingPool => Some(Terrain::Urban),
            ObjectKind::Harbor => Some(Terrain::Dock),
            _ => None,
        }
    }
}

/// One placed object: an oriented box (centre, length along `angle`, width across) in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldObject {
    /// What it is.
    pub kind: ObjectKind,
    /// Box centre.
    pub centre: Point,
    /// Extent along `angle`.
    pub length: f32,
    /// Extent across `angle`.
    pub width: f32,
    /// Orientation in radians from the x axis.
    pub angle: f32,
    /// Random bits for the renderer's per-object colour choice.
    pub variant: u32,
}

impl WorldObject {
    /// An object with variant 0.
    pub fn new(kind: ObjectKind, centre: Point, length: f32, width: f32, angle: f32) -> Self {
        WorldObject { kind, centre, length, width, angle, variant: 0 }
    }

    /// Sets the colour variant.
    pub fn with_variant(mut self, variant: u32) -> Self {
        self.variant = variant;
        self
    }

    /// The label as a dataset would give it: category and oriented-box polygon.
    pub fn label(&self) -> LabeledObject {
        LabeledObject {
            category: Category::new(self.kind.category_name()),
            polygon: oriented_box(self.centre, self.length, self.width, self.angle).to_vec(),
            difficult: false,
            truncated: false,
        }
    }
}
