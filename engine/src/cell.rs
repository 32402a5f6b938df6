//! The cell: stations and links as a petgraph graph, robots, workpiece types, typed ids.

use petgraph::graph::{DiGraph, EdgeIndex, NodeIndex};

use crate::time::Tick;

macro_rules! typed_id {
    ($(#[$m:meta])* $name:ident) => {
        $(#[$m])*
        ///
        /// Only the engine makes ids, from a validated scenario, so an id always names an
        /// entry of its scenario's tables; the outside reads [`Self::index`] and asks the
        /// scenario for an id by index (`Scenario::robot_id` and the like: checked).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub struct $name(pub(crate) u32);

        impl $name {
            /// The id as an index into the scenario's tables.
            #[inline]
            pub fn index(self) -> usize {
                self.0 as usize
            }
        }
    };
}

typed_id!(
    /// A station: a node of the cell graph.
    StationId
);
typed_id!(
    /// A link: a directed edge of the cell graph.
    LinkId
);
typed_id!(
    /// A transport robot.
    RobotId
);
typed_id!(
    /// A workpiece type.
    WpType
);

/// What a station does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StationKind {
    /// Holds the workpieces of the types it supplies until a robot picks them; unbounded.
    Source,
    /// Processes one workpiece at a time.
    Machine,
    /// Holds up to `capacity` workpieces of any type, FIFO per type.
    Buffer,
    /// Takes finished workpieces; unbounded.
    Sink,
}

impl StationKind {
    /// The lowercase name used in tables and errors.
    pub fn as_str(self) -> &'static str {
        match self {
            StationKind::Source => "source",
            StationKind::Machine => "machine",
            StationKind::Buffer => "buffer",
            StationKind::Sink => "sink",
        }
    }
}

/// A node of the cell graph.
#[derive(Clone, Debug)]
pub struct Station {
    pub name: String,
    pub kind: StationKind,
    /// Position on the work platform, millimetres.
    pub pos: (f64, f64),
    /// How many workpieces the station holds; `u32::MAX` for sources and sinks (unbounded).
    pub capacity: u32,
}

impl Station {
    /// Whether the station limits how many workpieces it holds.
    pub fn is_bounded(&self) -> bool {
        matches!(self.kind, StationKind::Machine | StationKind::Buffer)
    }
}

/// A directed edge `from -> to` of the cell graph.
#[derive(Clone, Debug)]
pub struct Link {
    pub from: StationId,
    pub to: StationId,
    /// Workpiece types allowed on the link.
    pub types: Vec<WpType>,
    /// Robots that can perform the link.
    pub robots: Vec<RobotId>,
    /// Loaded travel time for every robot, overriding the one computed from positions.
    pub duration: Option<Tick>,
    /// Loaded travel time for one robot, overriding `duration`.
    pub robot_durations: Vec<(RobotId, Tick)>,
}

/// One entry of a robot's fixed action list: move a workpiece of `ty` along `link`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Move {
    pub link: LinkId,
    pub ty: WpType,
}

/// A transporter.
#[derive(Clone, Debug)]
pub struct Robot {
    pub name: String,
    pub home: StationId,
    /// Millimetres per second.
    pub speed: f64,
    pub pick: Tick,
    pub place: Tick,
    /// The robot's fixed action list: its (link, type) pairs in scenario order.
    pub actions: Vec<Move>,
}

/// A workpiece type with its route.
#[derive(Clone, Debug)]
pub struct WpTypeDef {
    pub name: String,
    pub source: StationId,
    /// How many workpieces of this type the source holds: the episode target.
    pub quantity: u64,
    /// Release one workpiece every `interval` ticks instead of all at t = 0.
    pub interval: Option<Tick>,
    /// Process steps in order; each is a set of alternative machines.
    pub route: Vec<Vec<StationId>>,
    pub sink: StationId,
}

/// The cell graph: stations as nodes, links as edges. Node and edge indices are the
/// `StationId`s and `LinkId`s.
#[derive(Clone, Debug, Default)]
pub struct Cell {
    graph: DiGraph<Station, Link, u32>,
}

impl Cell {
    pub(crate) fn add_station(&mut self, station: Station) -> StationId {
        StationId(self.graph.add_node(station).index() as u32)
    }

    pub(crate) fn add_link(&mut self, link: Link) -> LinkId {
        let (a, b) = (NodeIndex::new(link.from.index()), NodeIndex::new(link.to.index()));
        LinkId(self.graph.add_edge(a, b, link).index() as u32)
    }

    /// The petgraph graph, for graph algorithms and message-passing learners.
    pub fn graph(&self) -> &DiGraph<Station, Link, u32> {
        &self.graph
    }

    pub fn station(&self, id: StationId) -> &Station {
        &self.graph[NodeIndex::new(id.index())]
    }

    pub fn link(&self, id: LinkId) -> &Link {
        &self.graph[EdgeIndex::new(id.index())]
    }

    pub fn station_count(&self) -> usize {
        self.graph.node_count()
    }

    pub fn link_count(&self) -> usize {
        self.graph.edge_count()
    }

    pub fn station_ids(&self) -> impl ExactSizeIterator<Item = StationId> + '_ {
        (0..self.graph.node_count() as u32).map(StationId)
    }

    pub fn link_ids(&self) -> impl ExactSizeIterator<Item = LinkId> + '_ {
        (0..self.graph.edge_count() as u32).map(LinkId)
    }

    pub fn stations(&self) -> impl Iterator<Item = &Station> + '_ {
        self.graph.node_weights()
    }

    pub fn links(&self) -> impl Iterator<Item = &Link> + '_ {
        self.graph.edge_weights()
    }

    /// The station at `index` (node order), if the cell has that many.
    pub fn station_id(&self, index: usize) -> Option<StationId> {
        (index < self.graph.node_count()).then_some(StationId(index as u32))
    }

    /// The link at `index` (edge order), if the cell has that many.
    pub fn link_id(&self, index: usize) -> Option<LinkId> {
        (index < self.graph.edge_count()).then_some(LinkId(index as u32))
    }

    pub fn station_by_name(&self, name: &str) -> Option<StationId> {
        self.graph.node_indices().find(|&n| self.graph[n].name == name).map(|n| StationId(n.index() as u32))
    }
}
