//! FMU PiezoStage
