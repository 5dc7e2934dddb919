# Intersection environment ([envs][intersection]) and the constrained cross-entropy method ([rl]).
set(dial_intersection_test_libraries dial_test_allocations)
if(DIAL_HAVE_STB)
  list(APPEND dial_intersection_test_libraries dial_stb)
endif()
dial_add_test(test-intersection SOURCES test_intersection.cpp test_cross_entropy_method.cpp
              LIBRARIES ${dial_intersection_test_libraries})
