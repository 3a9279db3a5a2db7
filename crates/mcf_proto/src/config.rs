//! Model configuration (serialised into every checkpoint).

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Which action head: the rows of the paper's hierarchical ablation
/// (Table 6), all on the same backbone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadKind {
    /// "BC w/ MLP head": a linear layer predicts world-frame actions.
    Mlp,
    /// "MCF only": a frame R_t; local actions from a linear layer.
    McfOnly,
    /// "World-Proto": prototype composition with R_t = I.
    WorldProto,
    /// "MCF + Proto": frame and prototypes, no regulariser.
    McfProto,
    /// "MCF + Proto + L_ortho".
    McfProtoOrtho,
    /// "MCF-Proto (full)": + L_smooth.
    Full,
}

impl HeadKind {
    /// Every head, in the paper's table order.
    pub const ALL: [HeadKind; 6] = [
        HeadKind::Mlp,
        HeadKind::McfOnly,
        HeadKind::WorldProto,
        HeadKind::McfProto,
        HeadKind::McfProtoOrtho,
        HeadKind::Full,
    ];

    /// Whether the head predicts a motion-centric frame.
    pub fn has_frame(self) -> bool {
        matches!(self, Self::McfOnly | Self::McfProto | Self::McfProtoOrtho | Self::Full)
    }
    /// Whether the head composes actions from prototypes.
    pub fn has_prototypes(self) -> bool {
        matches!(
            self,
            Self::WorldProto | Self::McfProto | Self::McfProtoOrtho | Self::Full
        )
    }
    /// Whether L_ortho is in the objective.
    pub fn uses_ortho(self) -> bool {
        matches!(self, Self::McfProtoOrtho | Self::Full)
    }
    /// Whether L_smooth is in the objective.
    pub fn uses_smooth(self) -> bool {
        matches!(self, Self::Full)
    }
    /// The name used in configs and tables.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Mlp => "mlp",
            Self::McfOnly => "mcf_only",
            Self::WorldProto => "world_proto",
            Self::McfProto => "mcf_proto",
            Self::McfProtoOrtho => "mcf_proto_ortho",
            Self::Full => "full",
        }
    }
    /// The paper's row label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Mlp => "BC w/ MLP head",
            Self::McfOnly => "MCF only",
            Self::WorldProto => "World-Proto",
            Self::McfProto => "MCF + Proto",
            Self::McfProtoOrtho => "MCF + Proto + L_ortho",
            Self::Full => "MCF-Proto (full)",
        }
    }
}

impl std::str::FromStr for HeadKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|k| k.as_str() == s).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|k| k.as_str()).collect();
            format!("unknown head `{s}`: use one of {}", names.join(", "))
        })
    }
}

/// The paper's `L_ortho = ‖BᵀB − I‖²_F` does not say what `B` is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrthoVariant {
    /// Σ_k ‖B_kᵀ B_k − I_d‖²_F: every prototype is an isometry of the
    /// latent scale vector (the default: it keeps each B_k well conditioned,
    /// which is the paper's stated purpose, and does not couple prototypes).
    PerPrototype,
    /// ‖BᵀB − I_d‖²_F with B the K prototypes stacked into a 3K × d matrix,
    /// i.e. Σ_k B_kᵀ B_k = I_d: the dictionary as a whole is a tight frame.
    /// (The other flattening, 3 × Kd, makes BᵀB rank ≤ 3 and can never
    /// reach I_{Kd}, so it is not offered.)
    Stacked,
}

/// The action head.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadConfig {
    /// Which ablation row.
    pub kind: HeadKind,
    /// Arms (one frame and one pair of gate vectors each).
    pub arms: usize,
    /// Chunk length H (actions predicted per observation).
    pub horizon: usize,
    /// K_t, translation prototypes.
    pub translation_prototypes: usize,
    /// K_r, rotation prototypes.
    pub rotation_prototypes: usize,
    /// d, the latent dimension of each prototype.
    pub latent_dim: usize,
    /// Hidden width of the frame MLP.
    pub frame_hidden: usize,
    /// Dimensions after Δx, Δr per arm (1: the gripper).
    pub rest_dims: usize,
    /// Which reading of L_ortho.
    pub ortho_variant: OrthoVariant,
    /// λ_ortho (used by heads with L_ortho).
    pub lambda_ortho: f64,
    /// λ_smooth (used by the full head).
    pub lambda_smooth: f64,
}

impl HeadConfig {
    /// The paper's head (appendix B: K_t = K_r = 16, d = 3, horizon 7 →
    /// here 8, the executed chunk) for `arms` arms with a 1-D gripper.
    pub fn paper(kind: HeadKind, arms: usize) -> Self {
        Self {
            kind,
            arms,
            horizon: 8,
            translation_prototypes: 16,
            rotation_prototypes: 16,
            latent_dim: 3,
            frame_hidden: 64,
            rest_dims: 1,
            ortho_variant: OrthoVariant::PerPrototype,
            lambda_ortho: 0.01,
            lambda_smooth: 0.1,
        }
    }

    /// Action dimensions of one arm and step: 6 + rest.
    pub fn arm_action_dims(&self) -> usize {
        6 + self.rest_dims
    }

    /// Check the numbers.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |what: &str| Err(ModelError::Config(what.to_owned()));
        if self.arms == 0 {
            return bad("arms must be at least 1");
        }
        if self.horizon == 0 {
            return bad("horizon must be at least 1");
        }
        if self.kind.has_prototypes() && (self.translation_prototypes == 0 || self.rotation_prototypes == 0) {
            return bad("prototype heads need at least one translation and one rotation prototype");
        }
        if self.latent_dim == 0 {
            return bad("latent_dim must be at least 1");
        }
        if self.kind.has_frame() && self.frame_hidden == 0 {
            return bad("frame_hidden must be at least 1");
        }
        if !(self.lambda_ortho >= 0.0 && self.lambda_smooth >= 0.0) {
            return bad("lambda_ortho and lambda_smooth must be ≥ 0");
        }
        Ok(())
    }
}

/// Backbone + head.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Length of the (normalised) state vector.
    pub state_dim: usize,
    /// Number of tasks (the task embedding's rows).
    pub tasks: usize,
    /// Width of the task embedding.
    pub task_embedding_dim: usize,
    /// Hidden layer widths of the state MLP; the last is h_t's width.
    pub hidden: Vec<usize>,
    /// The head.
    pub head: HeadConfig,
}

impl ModelConfig {
    /// Check the numbers.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.state_dim == 0 {
            return Err(ModelError::Config("state_dim must be at least 1".into()));
        }
        if self.tasks == 0 {
            return Err(ModelError::Config("at least one task is needed".into()));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(ModelError::Config(
                "hidden must list at least one non-zero width".into(),
            ));
        }
        self.head.validate()
    }

    /// Width of h_t.
    pub fn feature_dim(&self) -> usize {
        self.hidden.last().copied().unwrap_or(0)
    }
}
