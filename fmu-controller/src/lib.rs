//! FMU StageController
