add_library(foresight_session
  session.cc
)
add_library(foresight::session ALIAS foresight_session)
target_link_libraries(foresight_session
  PUBLIC foresight::model foresight::occupancy foresight::planning foresight::prediction)
